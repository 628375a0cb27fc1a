"""The config boundary (vicdmp.config): every misspelt key, bad value and broken cross-reference is an error
naming its key path before anything runs; defaults come from the schema alone."""

from __future__ import annotations

import copy
import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import CONFIG

from vicdmp import config as vconfig
from vicdmp.errors import InputError

REPO = Path(__file__).resolve().parents[1]


def _problems(cfg: dict) -> str:
    with pytest.raises(InputError) as err:
        vconfig.check(cfg, source="test.yaml")
    text = str(err.value)
    assert text.startswith("test.yaml: invalid config"), text
    return text


def _edited(path: str, value, delete: bool = False) -> dict:
    """config.yaml with ``path`` (dotted) set to ``value`` (or deleted)."""
    cfg = copy.deepcopy(CONFIG)
    *parents, last = path.split(".")
    node = cfg
    for key in parents:
        node = node[key]
    if delete:
        del node[last]
    else:
        node[last] = value
    return cfg


def test_the_shipped_config_passes_unchanged_and_is_not_modified():
    before = copy.deepcopy(CONFIG)
    out = vconfig.check(CONFIG)
    assert CONFIG == before
    assert out == CONFIG  # config.yaml states every key: no default changes what it runs
    assert out is not CONFIG and out["experiments"] is not CONFIG["experiments"]


@pytest.mark.parametrize("path, typo, meant", [
    ("experiments", "selectd", "experiments.selected"),      # silently planned all 35 scenarios before
    ("", "stifness", "stiffness"),                           # ran with the default stiffness
    ("stiffness", "variante", "stiffness.variant"),
    ("align", "TT", "align.T"),
    ("scene", "gravty", "scene.gravity"),
    ("controller.nullspace", "stifness", "controller.nullspace.stiffness"),
    ("generate.feasibility", "chek", "generate.feasibility.check"),
    ("experiments.scenarios.e2_left", "goal_scalling", "experiments.scenarios.e2_left.goal_scaling"),
])
def test_a_misspelt_key_is_an_error_naming_it_and_the_nearest_valid_key(path, typo, meant):
    cfg = copy.deepcopy(CONFIG)
    node = cfg
    for key in filter(None, path.split(".")):
        node = node[key]
    node[typo] = copy.deepcopy(node.get(meant.rsplit(".", 1)[-1], 1))
    text = _problems(cfg)
    where = f"{path}.{typo}" if path else typo
    assert f"{where}: unknown key; did you mean {meant}?" in text, text


def test_every_object_of_the_schema_is_closed():
    """additionalProperties at every level: no key of any section can be silently ignored."""
    open_objects = []

    def walk(node, where):
        if not isinstance(node, dict):
            return
        if "properties" in node and "additionalProperties" not in node:
            open_objects.append(where)
        for key, sub in node.get("properties", {}).items():
            walk(sub, f"{where}.{key}")
        if isinstance(node.get("additionalProperties"), dict):
            walk(node["additionalProperties"], f"{where}.*")
        for key, sub in node.get("definitions", {}).items():
            walk(sub, f"definitions.{key}")

    walk(vconfig.schema(), "(top)")
    assert open_objects == []


def test_each_enum_is_spelled_once_in_the_schema():
    inline = []

    def walk(node, where):
        if isinstance(node, dict):
            if "enum" in node and not re.fullmatch(r"definitions\.\w+", where):
                inline.append(where)
            for key, sub in node.items():
                walk(sub, f"{where}.{key}" if where else key)
        elif isinstance(node, list):
            for i, sub in enumerate(node):
                walk(sub, f"{where}[{i}]")

    walk(vconfig.schema(), "")
    assert inline == []
    assert vconfig.enum("goal_scaling") == ("goal", "none", "spatial")
    with pytest.raises(KeyError, match="no enum definitions.nope"):
        vconfig.enum("nope")


@pytest.mark.parametrize("path, value, words", [
    ("experiments.trials", "20", "experiments.trials: '20' is not of type 'integer'"),
    ("experiments.trials", 0, "experiments.trials: 0 is less than the minimum of 1"),
    ("experiments.scenarios.e2_left.goal_scaling", "spacial",
     "expected one of ['goal', 'none', 'spatial'], got 'spacial'; did you mean 'spatial'?"),
    ("controller.profiles.franka.damping", "2sqrt",
     "controller.profiles.franka.damping: expected one of ['sqrt2k', '2sqrtk', 'inertia'], got '2sqrt'"),
    ("robot.integrator", "implicit_fast", "did you mean 'implicitfast'?"),
])
def test_a_bad_value_names_its_key_and_what_was_expected(path, value, words):
    assert words in _problems(_edited(path, value))


@pytest.mark.parametrize("stiffness, words", [
    ({"mode": "constant", "translation": 550.0},
     "experiments.scenarios.e1_trans200.stiffness: 'rotation' is a required property"),
    ({"mode": "constant", "translation": 550.0, "rotation": "learned"},
     "experiments.scenarios.e1_trans200.stiffness.rotation: 'learned' is not of type 'number'"),
    ({"mode": "generalized", "start": [600, 600, 800, 30, 20, 20]},
     "experiments.scenarios.e1_trans200.stiffness: 'goal' is a required property"),
])
def test_each_stiffness_mode_gets_the_values_it_needs(stiffness, words):
    assert words in _problems(_edited("experiments.scenarios.e1_trans200.stiffness", stiffness))


def test_a_missing_required_key_is_named():
    assert "align: 'T' is a required property" in _problems(_edited("align.T", None, delete=True))


def test_a_scenario_needs_cup_bottle_and_stiffness_or_a_base():
    cfg = _edited("experiments.scenarios.e2_left", {"experiment": "E2", "cup": "left"})
    assert "experiments.scenarios.e2_left: expected a scenario with cup, bottle and stiffness" in _problems(cfg)


def test_every_problem_is_reported_at_once():
    cfg = _edited("stifness", {})
    cfg["align"]["TT"] = 1.0
    cfg["experiments"]["trials"] = -1
    text = _problems(cfg)
    assert "(3 problems)" in text and "stifness" in text and "align.TT" in text and "experiments.trials" in text


@pytest.mark.parametrize("path, value, words", [
    ("stiffness.translation", {"kmin": 600.0, "kmax": 550.0},
     "stiffness.translation: expected kmin < kmax, got kmin 600.0 and kmax 550.0"),
    ("stiffness.rotation", {"kmin": 1.0, "kmax": 20.0},
     "stiffness.rotation: [kmin, kmax] = [1.0, 20.0] is not inside experiments.k_limits.rotation [2.0, 300.0]"),
    ("experiments.k_limits.translation", [3000.0, 50.0], "experiments.k_limits.translation: expected [low, high]"),
    ("experiments.phases.reach", [4.0, 1.0], "experiments.phases.reach: expected [start, end] with start < end"),
    ("align.hold", 11.0, "align.hold: expected less than align.T = 11.0 s"),
    ("experiments.selected", [], "experiments.selected: expected scenario names or null (all), got an empty list"),
    ("experiments.selected", ["e2_lft"], "experiments.selected[0]: no scenario 'e2_lft'"),
    ("experiments.scenarios.e2_left.cup", "centre", "experiments.scenarios.e2_left.cup: no cup of scene.cups 'centre'"),
    ("experiments.scenarios.e2_left.bottle", "glas", "did you mean 'glass'?"),
    ("experiments.scenarios.push_pour_200.base", "e1_trans20", "push_pour_200.base: no scenario 'e1_trans20'"),
    ("experiments.scenarios.push_pour_200.base", "push_reach_200", "'push_reach_200' has a base itself"),
    ("experiments.reference_cup", "midle", "experiments.reference_cup: no cup of scene.cups 'midle'"),
    ("generate.bottle", "can", "generate.bottle: no bottle of scene.bottles 'can'"),
    ("sim_vs_real.bottle", "can", "sim_vs_real.bottle: no bottle of scene.bottles 'can'"),
    ("controller.profile", "frank", "controller.profile: no entry of controller.profiles 'frank'"),
    ("scene.cup.wall", 0.05, "scene.cup.wall: expected less than the radius 0.04 m and the height 0.1 m, got 0.05 m"),
    ("scene.bottles.glass.mouth_radius", 0.05,
     "scene.bottles.glass.mouth_radius: expected at most the bottle's radius 0.0375 m, got 0.05 m"),
    # stiffness set by hand inside experiments.k_limits (caught at rollout time before)
    ("experiments.scenarios.e1_trans200.stiffness", {"mode": "constant", "translation": 1.0e6, "rotation": 20.0},
     "experiments.scenarios.e1_trans200.stiffness.translation: 1000000.0 N/m is outside experiments.k_limits.translation "
     "[50, 3000] N/m"),
    ("experiments.scenarios.e1_trans200.stiffness", {"mode": "learned", "translation": "learned", "rotation": 0.5},
     "experiments.scenarios.e1_trans200.stiffness.rotation: 0.5 N·m/rad is outside experiments.k_limits.rotation [2, 300]"),
    ("experiments.scenarios.e3_left_authors.stiffness.goal", [800, 800, 5000, 40, 30, 30],
     "experiments.scenarios.e3_left_authors.stiffness.goal[2]: 5000 is outside experiments.k_limits.translation [50, 3000]"),
])
def test_cross_field_errors_are_caught_before_any_job(path, value, words):
    assert words in _problems(_edited(path, value))


def test_a_cup_on_the_robot_base_is_refused():
    text = _problems(_edited("scene.cups.left", [0.05, 0.0, 0.397]))
    assert "scene.cups.left: a cup of radius" in text and "overlaps the robot base" in text
    assert "scene.cups.middle" not in text


def test_defaults_come_from_the_schema_and_fill_what_a_config_leaves_out():
    cfg = copy.deepcopy(CONFIG)
    del cfg["generate"], cfg["recording"], cfg["align"]["median_window"], cfg["robot"]["integrator"], cfg["scene"]["gravity"]
    del cfg["experiments"]["selected"], cfg["experiments"]["variation"]["fill_rel"], cfg["scene"]["liquid"]
    out = vconfig.check(cfg)
    defaults = vconfig.defaults()
    assert out["generate"] == defaults["generate"] and out["recording"] == defaults["recording"]
    assert out["align"]["median_window"] == 0.05 and out["robot"]["integrator"] == "implicitfast"
    assert out["scene"]["gravity"] == 9.81
    assert out["experiments"]["selected"] is None and out["experiments"]["variation"]["fill_rel"] == 0.0
    assert out["scene"]["liquid"] == {"exit_speed": None}
    # the shipped config states the same values as the defaults of the sections it leaves nothing out of
    assert CONFIG["generate"] == defaults["generate"] and CONFIG["recording"] == defaults["recording"]


def test_no_default_is_filled_into_a_scenario():
    """A perturbed scenario takes its base's keys: a default there would override them."""
    out = vconfig.check(CONFIG)
    assert out["experiments"]["scenarios"] == CONFIG["experiments"]["scenarios"]
    assert "goal_scaling" not in out["experiments"]["scenarios"]["push_pour_200"]


def test_selected_scenarios_keep_the_config_order():
    cfg = _edited("experiments.selected", ["e2_right", "e1_trans200"])
    assert vconfig.selected_scenarios(vconfig.check(cfg)) == ["e1_trans200", "e2_right"]
    assert vconfig.selected_scenarios(vconfig.check(CONFIG)) == list(CONFIG["experiments"]["scenarios"])


@pytest.mark.parametrize("path, value", [
    ("experiments.selected", ["push_pour_learned", "e1_trans200"]),  # the subset a run covers
    ("experiments.push.tolerance", 0.01),  # the push test's analysis
    ("experiments.success.sensitivity.contact_force_max", [0.0, 1.0]),  # the metrics' threshold grid
    ("experiments.scenarios.e1_trans200.cup", "left"),  # another scenario
])
def test_a_rollouts_config_view_leaves_out_what_no_rollout_reads(path, value):
    """A scenario's view (the simulate rule's params, hashed into its logs) is unchanged by these edits,
    so none reruns its rollouts."""
    before = vconfig.scenario_view(vconfig.check(CONFIG), "push_pour_learned")
    assert before == vconfig.scenario_view(vconfig.check(_edited(path, value)), "push_pour_learned")


@pytest.mark.parametrize("path, value", [
    ("experiments.hold", 2.0),
    ("experiments.success.spill_tolerance", 0.1),  # the outcome's criterion
    ("experiments.scenarios.e2_middle.cup", "left"),  # the base whose trials a pushed scenario repeats
    ("experiments.scenarios.push_pour_learned.perturbation.magnitude", 10.0),  # its own entry
    ("robot.timestep", 0.002),
])
def test_a_rollouts_config_view_holds_what_its_rollouts_read(path, value):
    before = vconfig.scenario_view(vconfig.check(CONFIG), "push_pour_learned")
    view = vconfig.scenario_view(vconfig.check(_edited(path, value)), "push_pour_learned")
    assert view != before
    assert set(view) == set(vconfig.SIM_SECTIONS) | {"experiments"}
    assert set(view["experiments"]["scenarios"]) == {"push_pour_learned", "e2_middle"}


def test_load_names_the_file(tmp_path):
    path = tmp_path / "my.yaml"
    path.write_text(yaml.safe_dump(_edited("align.TT", 1.0)))
    with pytest.raises(InputError, match=rf"(?s){re.escape(str(path))}: invalid config .*align.TT: unknown key; did you mean align.T\?"):
        vconfig.load(path)
    assert vconfig.load(REPO / "config.yaml") == CONFIG


def test_the_workflow_refuses_a_misspelt_key_before_planning_any_job(tmp_path):
    """`snakemake -n` with a typo in --config: the error names the key and nothing is planned."""
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(CONFIG, sort_keys=False))
    env = dict(os.environ, PYTHONPATH=str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--directory", str(tmp_path),
         "-n", "--quiet", "rules", "--config", "experiments={selectd: [e2_left]}"],
        capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode != 0
    assert "experiments.selectd: unknown key; did you mean experiments.selected?" in proc.stdout + proc.stderr
    assert "simulate" not in proc.stdout


def test_the_controller_fields_are_the_schema_keys():
    """vicdmp.config.Controller holds every key of config ``controller`` but the profile's names, and
    every key a profile or a scenario may set: the dataclass and the schema cannot drift apart."""
    props = vconfig.schema()["properties"]["controller"]["properties"]
    fields = {f.name for f in dataclasses.fields(vconfig.Controller)}
    assert fields == set(props) - {"profile", "profiles"}
    assert set(vconfig.schema()["definitions"]["controller_settings"]["properties"]) <= fields
    scenario = vconfig.schema()["properties"]["experiments"]["properties"]["scenarios"]["additionalProperties"]
    assert set(scenario["properties"]["controller"]["properties"]) - {"profile"} <= fields


def test_the_controller_takes_its_profile_under_the_section_and_the_scenario():
    franka = CONFIG["controller"]["profiles"]["franka"]
    ctrl = vconfig.controller(CONFIG)
    assert isinstance(ctrl, vconfig.Controller)
    assert {k: getattr(ctrl, k) for k in franka} == franka
    assert ctrl.zeta == CONFIG["controller"]["zeta"] and ctrl.tank == CONFIG["controller"]["tank"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        ctrl.damping = "inertia"
    # a scenario's key wins over the profile; its profile replaces the section's
    over = vconfig.controller(CONFIG, {"damping": "inertia"})
    assert over.damping == "inertia" and over.orientation_error == franka["orientation_error"]
    ideal = vconfig.controller(CONFIG, {"profile": "ideal"})
    assert ideal.as_dict() == {**ctrl.as_dict(), **CONFIG["controller"]["profiles"]["ideal"]}
    # a key set in the section wins over any profile, the scenario's too
    cfg = _edited("controller.damping", "sqrt2k")
    assert vconfig.controller(cfg, {"profile": "ideal"}).damping == "sqrt2k"
    # a scenario's tank completes the section's
    tank = vconfig.controller(CONFIG, {"tank": {"enabled": True}}).tank
    assert tank == {**CONFIG["controller"]["tank"], "enabled": True} and CONFIG["controller"]["tank"]["enabled"] is False
    with pytest.raises(InputError, match=r"controller.profile: 'kuka' is not in controller.profiles \(have \['franka', 'ideal'\]\)"):
        vconfig.controller(CONFIG, {"profile": "kuka"})


def test_a_controller_missing_a_setting_that_no_profile_gives_is_refused():
    cfg = _edited("controller.profile", None, delete=True)
    assert "controller: missing ['damping', 'orientation_error', 'damped_velocity', 'torque_rate_limit', " \
           "'nullspace_projector']" in _problems(cfg)
    cfg = copy.deepcopy(CONFIG)
    cfg["controller"]["profiles"]["partial"] = {"damping": "inertia"}
    cfg["experiments"]["scenarios"]["e2_left"]["controller"] = {"profile": "partial"}
    text = _problems(cfg)
    assert "experiments.scenarios.e2_left.controller: missing ['orientation_error', 'damped_velocity', " \
           "'torque_rate_limit', 'nullspace_projector'] with its profile" in text
    assert text.count("missing") == 1  # the other scenarios take the section's profile, which is complete
