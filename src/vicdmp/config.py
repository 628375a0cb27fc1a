"""The one config boundary: load config.yaml, validate it, fill its defaults, check it across sections.

Every entry point goes through here before it reads a config value: the Snakefile
(workflow/rules/common.smk, before any job is planned) and every ``vicdmp`` command.

* **Schema** (workflow/schemas/config.schema.yaml, JSON Schema 2020-12): types,
  ranges, enums (each defined once under ``definitions`` and reused, see
  :func:`enum`) and closed objects (``additionalProperties: false`` at every
  level): a misspelt key is an error naming its path and the nearest valid key.
* **Defaults** live in the schema only (its ``default`` keywords); :func:`check`
  fills them in, so a key with a default is present in the config it hands on.
* **Cross-field checks** the schema cannot state: kmin < kmax, scenario stiffness
  inside ``experiments.k_limits``, complete controller settings, the cups, bottles,
  base scenarios and controller profiles that entries name exist, a non-empty
  ``experiments.selected`` of known scenarios, ordered phase windows and bounds, a
  cup wall thinner than the cup, a bottle's mouth no wider than the bottle.

Every failure is an :class:`~vicdmp.errors.InputError` naming the source, the key
path, what was expected and what came; all the errors found are reported at once.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import math
from pathlib import Path
from typing import Any, Iterator, Mapping

from vicdmp.errors import InputError
from vicdmp.fileio import read_yaml, yaml_load

__all__ = ["SCHEMA_PATH", "schema", "enum", "defaults", "load", "check", "selected_scenarios", "scenario",
           "scenario_view", "SIM_SECTIONS", "Controller", "controller"]

#: The workflow's config schema (the package is installed editable from the repository).
SCHEMA_PATH = Path(__file__).resolve().parents[2] / "workflow" / "schemas" / "config.schema.yaml"

#: Most errors listed in one message (the rest are counted).
_MAX_ERRORS = 12


@functools.cache
def schema() -> dict:
    """The config schema as a mapping (read once)."""
    if not SCHEMA_PATH.is_file():
        raise InputError(f"{SCHEMA_PATH}: the config schema is missing (install vicdmp editable from the repository)")
    return yaml_load(SCHEMA_PATH.read_text(encoding="utf-8"))


def enum(name: str) -> tuple[str, ...]:
    """The values of the schema's enum ``definitions.<name>`` (the one place an enum is spelled)."""
    node = schema()["definitions"].get(name)
    if not isinstance(node, Mapping) or "enum" not in node:
        raise KeyError(f"config schema: no enum definitions.{name}")
    return tuple(node["enum"])


def _deref(node: Mapping) -> Mapping:
    while isinstance(node, Mapping) and "$ref" in node:
        ref = node["$ref"]
        if not ref.startswith("#/"):
            raise KeyError(f"config schema: only local $ref are supported, got {ref!r}")
        target: Any = schema()
        for part in ref[2:].split("/"):
            target = target[part]
        node = target
    return node


def _default(node: Mapping) -> tuple[bool, Any]:
    """(has a default, the default) of a property's schema, looking through ``$ref``."""
    if "default" in node:
        return True, node["default"]
    target = _deref(node)
    return ("default" in target), target.get("default")


def _fill(instance: Any, node: Mapping) -> None:
    """Fill the schema's defaults into ``instance`` (in place), recursively."""
    node = _deref(node)
    if not isinstance(instance, dict) or node.get("x-fill", True) is False:
        return
    props = node.get("properties", {})
    for key, sub in props.items():
        if key not in instance:
            has, value = _default(sub)
            if has:
                instance[key] = copy.deepcopy(value)
        if key in instance:
            _fill(instance[key], sub)
    extra = node.get("additionalProperties")
    if isinstance(extra, Mapping):
        for key, value in instance.items():
            if key not in props:
                _fill(value, extra)


def defaults() -> dict:
    """Every default of the schema, as a config (the sections that have them)."""
    out: dict = {}
    _fill(out, schema())
    return out


def _path(parts) -> str:
    return ".".join(str(p) for p in parts) or "(top level)"


def _describe(error) -> Iterator[str]:
    """One line per problem of a jsonschema error, with the key path and a suggestion."""
    where = list(error.absolute_path)
    if error.validator == "additionalProperties" and error.validator_value is False:
        known = sorted(error.schema.get("properties", {}))
        for key in error.instance:
            if key in known:
                continue
            near = difflib.get_close_matches(str(key), known, n=1, cutoff=0.6)
            hint = f"did you mean {_path([*where, near[0]])}? " if near else ""
            yield f"{_path([*where, key])}: unknown key; {hint}expected one of {known}"
        return
    if error.validator == "enum":
        near = difflib.get_close_matches(str(error.instance), [str(v) for v in error.validator_value], n=1, cutoff=0.6)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        yield f"{_path(where)}: expected one of {list(error.validator_value)}, got {error.instance!r}{hint}"
        return
    if error.validator == "required":
        yield f"{_path(where)}: {error.message} (expected it in the config)"
        return
    if error.validator in ("anyOf", "oneOf") and "description" in error.schema:
        yield f"{_path(where)}: expected {error.schema['description']}"
        return
    yield f"{_path(where)}: {error.message}"


def _schema_errors(cfg: Mapping) -> list[str]:
    import jsonschema  # lazily: importing the enums must not cost the validator

    validator = jsonschema.Draft202012Validator(schema())
    lines: list[str] = []
    for error in sorted(validator.iter_errors(cfg), key=lambda e: [str(p) for p in e.absolute_path]):
        lines.extend(_describe(error))
    return lines


def _bounds_errors(cfg: Mapping) -> Iterator[str]:
    for group in ("translation", "rotation"):
        b = cfg["stiffness"][group]
        if not b["kmin"] < b["kmax"]:
            yield f"stiffness.{group}: expected kmin < kmax, got kmin {b['kmin']} and kmax {b['kmax']}"
        lo, hi = cfg["experiments"]["k_limits"][group]
        if not lo < hi:
            yield f"experiments.k_limits.{group}: expected [low, high] with low < high, got {[lo, hi]}"
        elif not (lo <= b["kmin"] and b["kmax"] <= hi):
            yield (f"stiffness.{group}: [kmin, kmax] = [{b['kmin']}, {b['kmax']}] is not inside "
                   f"experiments.k_limits.{group} {[lo, hi]}")
    for name, (a, b) in cfg["experiments"]["phases"].items():
        if a is not None and b is not None and not a < b:
            yield f"experiments.phases.{name}: expected [start, end] with start < end (s), got {[a, b]}"
    cup = cfg["scene"]["cup"]
    if not (cup["wall"] < cup["radius"] and cup["wall"] < cup["height"]):
        yield (f"scene.cup.wall: expected less than the radius {cup['radius']} m and the height "
               f"{cup['height']} m, got {cup['wall']} m")
    for name, bottle in cfg["scene"]["bottles"].items():
        if not bottle["mouth_radius"] <= bottle["radius"]:
            yield (f"scene.bottles.{name}.mouth_radius: expected at most the bottle's radius {bottle['radius']} m, "
                   f"got {bottle['mouth_radius']} m")
    align = cfg["align"]
    if not align["hold"] < align["T"]:
        yield f"align.hold: expected less than align.T = {align['T']} s, got {align['hold']} s"


def _k_limit_errors(cfg: Mapping) -> Iterator[str]:
    """Stiffness a scenario sets by hand (constant groups, ``generalized`` start and goal) inside
    ``experiments.k_limits``; the profile a DMP generates between them is clamped to the limits instead."""
    lim = cfg["experiments"]["k_limits"]
    for name, sc in cfg["experiments"]["scenarios"].items():
        if "stiffness" not in sc:
            continue  # a perturbed scenario's is its base's
        st, where = sc["stiffness"], f"experiments.scenarios.{name}.stiffness"
        for group, unit in (("translation", "N/m"), ("rotation", "N·m/rad")):
            lo, hi = lim[group]
            value = st[group] if group in st else "learned"  # absent: the learned profile
            if value != "learned" and not (math.isfinite(value) and lo <= value <= hi):
                yield f"{where}.{group}: {value!r} {unit} is outside experiments.k_limits.{group} [{lo:g}, {hi:g}] {unit}"
        for key in ("start", "goal") if st["mode"] == "generalized" else ():  # the schema requires both there
            for j, k in enumerate(st[key]):
                group = "translation" if j < 3 else "rotation"
                lo, hi = lim[group]
                if not (math.isfinite(k) and lo <= k <= hi):
                    yield f"{where}.{key}[{j}]: {k:g} is outside experiments.k_limits.{group} [{lo:g}, {hi:g}]"


def _named(where: str, value: Any, have: Mapping, what: str) -> Iterator[str]:
    if value is not None and value not in have:
        near = difflib.get_close_matches(str(value), list(have), n=1, cutoff=0.6)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        yield f"{where}: no {what} {value!r} (have {sorted(have)}){hint}"


def _reference_errors(cfg: Mapping) -> Iterator[str]:
    """Names that must exist: cups, bottles, base scenarios, controller profiles, selected scenarios."""
    scene, exp, ctrl = cfg["scene"], cfg["experiments"], cfg["controller"]
    cups, bottles, scenarios = scene["cups"], scene["bottles"], exp["scenarios"]
    profiles = ctrl.get("profiles", {})
    if "profile" in ctrl:
        yield from _named("controller.profile", ctrl["profile"], profiles, "entry of controller.profiles")
    yield from _named("experiments.reference_cup", exp.get("reference_cup"), cups, "cup of scene.cups")
    yield from _named("experiments.reference_bottle", exp.get("reference_bottle"), bottles, "bottle of scene.bottles")
    if "generate" in cfg:
        yield from _named("generate.cup", cfg["generate"].get("cup"), cups, "cup of scene.cups")
        yield from _named("generate.bottle", cfg["generate"].get("bottle"), bottles, "bottle of scene.bottles")
    if "sim_vs_real" in cfg:
        yield from _named("sim_vs_real.bottle", cfg["sim_vs_real"]["bottle"], bottles, "bottle of scene.bottles")
    for name, sc in scenarios.items():
        where = f"experiments.scenarios.{name}"
        base = sc.get("base")
        if base is not None:
            if base not in scenarios:
                yield from _named(f"{where}.base", base, scenarios, "scenario")
                continue
            if "base" in scenarios[base]:
                yield f"{where}.base: {base!r} has a base itself; expected an unperturbed scenario"
                continue
        merged = {**scenarios.get(base, {}), **sc}
        yield from _named(f"{where}.cup", merged.get("cup"), cups, "cup of scene.cups")
        yield from _named(f"{where}.bottle", merged.get("bottle"), bottles, "bottle of scene.bottles")
        if "profile" in sc.get("controller", {}):
            yield from _named(f"{where}.controller.profile", sc["controller"]["profile"], profiles,
                              "entry of controller.profiles")
    selected = exp.get("selected")
    if selected is not None:
        if not selected:
            yield "experiments.selected: expected scenario names or null (all), got an empty list"
        for i, name in enumerate(selected):
            yield from _named(f"experiments.selected[{i}]", name, scenarios, "scenario")


def _controller_errors(cfg: Mapping) -> Iterator[str]:
    """A controller (the section's, or a scenario's with its overrides) that lacks a setting its profile did not fill."""
    missing = _missing_settings(_controller_settings(cfg, {}))
    if missing:
        yield (f"controller: missing {missing}; expected them in controller or in its profile "
               f"(controller.profiles.{cfg['controller'].get('profile')})")
        return
    for name in cfg["experiments"]["scenarios"]:
        missing = _missing_settings(_controller_settings(cfg, scenario(cfg, name)["controller"]))
        if missing:
            yield (f"experiments.scenarios.{name}.controller: missing {missing} with its profile; expected them "
                   "in the scenario's controller, in controller or in the profile")


def _cup_base_errors(cfg: Mapping) -> Iterator[str]:
    """A cup whose footprint overlaps the robot base (vicdmp.sim.scene.cups_on_base)."""
    from vicdmp.sim.scene import cups_on_base

    for name, message in cups_on_base(cfg["scene"]).items():
        yield f"scene.cups.{name}: {message}"


def check(cfg: Mapping, source: str = "config") -> dict:
    """Validate a config, fill its defaults and check it across sections.

    Parameters
    ----------
    cfg : mapping
        A config as read from YAML (not modified).
    source : str
        What the config came from (a file name), the start of every error message.

    Returns
    -------
    dict
        A deep copy with every schema default filled in.

    Raises
    ------
    InputError
        Listing every problem found, each with its key path, what was expected and what came.
    """
    if not isinstance(cfg, Mapping):
        raise InputError(f"{source}: expected a mapping (a config), got {type(cfg).__name__}")
    out = copy.deepcopy(dict(cfg))
    problems = _schema_errors(out)
    if not problems:
        _fill(out, schema())
        problems = [*_bounds_errors(out), *_k_limit_errors(out), *_reference_errors(out)]
    if not problems:
        problems = [*_controller_errors(out), *_cup_base_errors(out)]
    if problems:
        shown = problems[:_MAX_ERRORS]
        more = f"\n  ... and {len(problems) - len(shown)} more" if len(problems) > len(shown) else ""
        raise InputError(f"{source}: invalid config ({len(problems)} problem{'s' * (len(problems) > 1)}):\n  "
                         + "\n  ".join(shown) + more)
    return out


def load(path: str | Path) -> dict:
    """Read a config file and :func:`check` it."""
    return check(read_yaml(path), source=str(path))


def selected_scenarios(cfg: Mapping) -> list[str]:
    """The scenarios a run covers: ``experiments.selected`` in the config's order, or all (a checked config)."""
    scenarios = cfg["experiments"]["scenarios"]
    chosen = cfg["experiments"]["selected"]
    return list(scenarios) if chosen is None else [n for n in scenarios if n in chosen]


#: Config sections a rollout depends on besides ``experiments`` (the learning sections are there so that a
#: rollout can check its skill's provenance); the config hash in a log's metadata is over these.
SIM_SECTIONS = ("seed", "robot", "controller", "scene", "recording", "align", "gmr", "dmp")
#: Keys of ``experiments`` that no rollout reads: the scenarios (a rollout sees its own and its base),
#: the subset a run covers and the push test's analysis settings.
_NOT_ROLLOUT_KEYS = ("scenarios", "selected", "push")


def scenario_view(cfg: Mapping, name: str) -> dict:
    """The part of ``cfg`` a rollout of scenario ``name`` sees: the rule's params and the hash in its logs.

    Editing anything else (another scenario, ``experiments.selected``, ``experiments.push``, the
    sensitivity grid of ``experiments.success``) reruns no rollout of ``name``.
    """
    exp = {k: v for k, v in cfg["experiments"].items() if k not in _NOT_ROLLOUT_KEYS}
    scenarios = cfg["experiments"]["scenarios"]
    exp["scenarios"] = {name: scenarios[name]}
    base = scenarios[name]["base"] if "base" in scenarios[name] else None
    if base in scenarios:  # a perturbed scenario repeats its base's trials
        exp["scenarios"][base] = scenarios[base]
    if "success" in exp:  # the thresholds of the sensitivity table are the metrics' business
        exp["success"] = {k: v for k, v in exp["success"].items() if k != "sensitivity"}
    view = {k: cfg[k] for k in SIM_SECTIONS if k in cfg}
    view["experiments"] = exp
    return view


def scenario(cfg: Mapping, name: str) -> dict:
    """The settings of scenario ``name`` of a checked config, resolved (a new dict).

    A perturbed scenario (one with a ``base``) takes its base's keys under its
    own; keys still missing take the scenario schema's defaults (``experiment``
    "", ``goal`` cup, ``goal_scaling`` goal, ``controller`` {}, a stiffness
    group's value ``learned``), and
    ``stiffness_scaling`` follows the goal scaling: ``none`` with
    ``goal_scaling: none``, else ``goal``.
    """
    scenarios = cfg["experiments"]["scenarios"]
    if name not in scenarios:
        raise InputError(f"experiments.scenarios: no scenario {name!r} (have {sorted(scenarios)})")
    own = scenarios[name]
    out = copy.deepcopy({**scenarios[own["base"]], **own} if "base" in own else dict(own))
    _fill(out, schema()["properties"]["experiments"]["properties"]["scenarios"]["additionalProperties"])
    if "stiffness_scaling" not in out:
        out["stiffness_scaling"] = "none" if out["goal_scaling"] == "none" else "goal"
    return out


@dataclasses.dataclass(frozen=True)
class Controller:
    """The variable impedance controller's settings for a rollout, resolved by :func:`controller`.

    The fields are the keys of config ``controller`` less ``profile`` and
    ``profiles`` (tests/test_config.py holds them to the schema); units and
    meanings in config.yaml. ``nullspace.posture`` is optional (absent: the
    initial configuration); ``tank`` has ``initial``, ``max`` and ``min`` when enabled.
    """

    damping: str
    zeta: float
    orientation_error: str
    damped_velocity: str
    torque_rate_limit: float | None
    nullspace_projector: str
    nullspace: Mapping
    divergence: Mapping
    dynamics_update_every: int
    tank: Mapping

    def as_dict(self) -> dict:
        """The settings as a plain mapping (for an outcome's JSON)."""
        return dataclasses.asdict(self)


def _controller_settings(cfg: Mapping, overrides: Mapping) -> dict:
    """Config ``controller`` under ``overrides`` (a scenario's), its ``tank`` completed by theirs, and the
    named profile's keys where neither sets one."""
    section = cfg["controller"]
    merged = {**section, **overrides}
    if "tank" in overrides:
        merged["tank"] = {**section["tank"], **overrides["tank"]}
    name = merged.pop("profile", None)
    profiles = merged.pop("profiles", {})
    if name is None:
        return merged
    if name not in profiles:
        raise InputError(f"controller.profile: {name!r} is not in controller.profiles (have {sorted(profiles)})")
    return {**profiles[name], **merged}


def _missing_settings(settings: Mapping) -> list[str]:
    return [f.name for f in dataclasses.fields(Controller) if f.name not in settings]


def controller(cfg: Mapping, overrides: Mapping | None = None) -> Controller:
    """The controller settings of a checked config, resolved once for a rollout.

    Parameters
    ----------
    cfg : mapping
        A checked config (:func:`check`); its ``controller`` section is read.
    overrides : mapping, optional
        A scenario's ``controller`` block: its keys win over the section's, its
        ``tank`` keys complete the section's ``tank``, its ``profile`` replaces the
        section's.

    The named profile (``controller.profiles.<profile>``) supplies every
    setting that neither the section nor the overrides give; the result has
    every field of :class:`Controller` (:func:`check` has made sure of that).
    """
    settings = _controller_settings(cfg, dict(overrides or {}))
    missing = _missing_settings(settings)
    if missing:
        raise InputError(f"controller: missing {missing}; expected them in controller, its profile or the scenario")
    return Controller(**{f.name: settings[f.name] for f in dataclasses.fields(Controller)})
