"""benchmarks/mutation.py's bookkeeping: the score after a rerun of a module's survivors and unchecked mutants."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytest.importorskip("mutmut")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import mutation  # noqa: E402


def _before():
    return {"mutants": 10, "checked": 8, "killed": 5, "score": 5 / 8, "source_sha256": "abc",
            "survivors": {"m.x_f__mutmut_1": {"status": "survived", "diff": "d1"},
                          "m.x_f__mutmut_2": {"status": "survived", "diff": "d2"},
                          "m.x_f__mutmut_3": {"status": "no tests", "diff": "d3"}},
            "unchecked": ["m.x_g__mutmut_1", "m.x_g__mutmut_2"]}


def test_a_rerun_adds_the_newly_killed_and_checked_to_the_recorded_run(monkeypatch):
    monkeypatch.setattr(mutation, "_source_hash", lambda module: "abc")
    monkeypatch.setattr(mutation, "_diffs", lambda work, path, names: {n: f"diff of {n}" for n in names})
    names = sorted([*_before()["survivors"], *_before()["unchecked"]])
    # exit codes: 1 killed, 0 survived, None not checked (the run stopped)
    codes = {"m.x_f__mutmut_1": 1, "m.x_f__mutmut_2": None, "m.x_f__mutmut_3": 0,
             "m.x_g__mutmut_1": 1, "m.x_g__mutmut_2": None, "m.x_h__mutmut_1": None}
    res = mutation._merge_rerun(Path("."), "stiffness", _before(), codes, names)
    assert (res["mutants"], res["checked"], res["killed"]) == (10, 9, 7)
    assert res["score"] == pytest.approx(7 / 9)
    assert res["unchecked"] == ["m.x_g__mutmut_2"]
    assert res["survivors"] == {"m.x_f__mutmut_2": {"status": "survived", "diff": "d2"},  # kept as recorded
                                "m.x_f__mutmut_3": {"status": "survived", "diff": "diff of m.x_f__mutmut_3"}}
    assert res["previous"]["killed"] == 5


def test_a_rerun_refuses_a_changed_source(monkeypatch):
    monkeypatch.setattr(mutation, "_source_hash", lambda module: "other")
    monkeypatch.setattr(mutation, "_diffs", lambda work, path, names: {})
    with pytest.raises(SystemExit, match="the source changed since the recorded run"):
        mutation._merge_rerun(Path("."), "stiffness", _before(), {}, ["m.x_f__mutmut_1"])
    old = _before()
    del old["source_sha256"]  # an older record: its survivors' diffs are compared
    monkeypatch.setattr(mutation, "_diffs", lambda work, path, names: {"m.x_f__mutmut_1": "d1", "m.x_f__mutmut_2": "d2",
                                                                       "m.x_f__mutmut_3": "changed"})
    with pytest.raises(SystemExit):
        mutation._merge_rerun(Path("."), "stiffness", old, {}, sorted(old["survivors"]))


_EQUIVALENTS = """# Surviving mutants judged equivalent

## stiffness

| mutant | change | why equivalent |
|---|---|---|
| x_f 1, 3-5; `x_g` 7 | `dtype` dropped | same values |
| xǁCǁm 2 | a method's mutant | same values |

Not equivalent, not killed:

| mutant | change | why not killed |
|---|---|---|
| x_f 9 | a first-order difference | below the tolerance |

## outcome: the liquid's physics (`vicdmp.sim.pour`)

| mutant | change | why equivalent |
|---|---|---|
| x_f 9 | same name, another module | same values |
"""


def test_the_equivalents_tables_are_read_per_module_with_ranges_and_only_when_judged_equivalent():
    listed = mutation.listed_equivalents(_EQUIVALENTS)
    assert listed == {"stiffness": {"x_f__mutmut_1", "x_f__mutmut_3", "x_f__mutmut_4", "x_f__mutmut_5",
                                    "x_g__mutmut_7", "xǁCǁm__mutmut_2"},
                      "outcome": {"x_f__mutmut_9"}}
    with pytest.raises(SystemExit, match=r"section 'stiffness'.*'x_h three'"):
        mutation.listed_equivalents(_EQUIVALENTS.replace("xǁCǁm 2", "x_h three"))


def test_the_project_equivalents_file_is_readable_and_names_mutants():
    listed = mutation.listed_equivalents(mutation.EQUIVALENTS.read_text())
    assert {"dmp", "metrics", "quaternion"} <= set(listed)
    assert set(listed) <= set(mutation.MODULES)
    assert "x_tracking_errors__mutmut_23" in listed["metrics"]
    assert all("__mutmut_" in n and n.startswith("x") for names in listed.values() for n in names)


def test_unjudged_prints_the_recorded_survivors_not_listed(monkeypatch, tmp_path, capsys):
    quality = tmp_path / "reports" / "quality"
    quality.mkdir(parents=True)
    survivors = {f"vicdmp.learn.stiffness.{n}": {"status": "survived", "diff": ""}
                 for n in ("x_f__mutmut_10", "x_f__mutmut_3", "x_f__mutmut_9", "xǁCǁm__mutmut_2", "x_h__mutmut_1")}
    record = {"mutants": 20, "checked": 20, "killed": 15, "score": 0.75, "survivors": survivors, "unchecked": []}
    (quality / "mutation.json").write_text(mutation.json.dumps({"stiffness": record}))
    (tmp_path / "equivalents.md").write_text(_EQUIVALENTS)
    monkeypatch.setattr(mutation, "ROOT", tmp_path)
    monkeypatch.setattr(mutation, "EQUIVALENTS", tmp_path / "equivalents.md")
    assert mutation.unjudged(record, mutation.listed_equivalents(_EQUIVALENTS)["stiffness"]) == [
        "vicdmp.learn.stiffness.x_f__mutmut_9", "vicdmp.learn.stiffness.x_f__mutmut_10",
        "vicdmp.learn.stiffness.x_h__mutmut_1"]
    assert mutation.main(["--unjudged", "stiffness", "logmap"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("stiffness: 5 survivors in the recorded run (complete), 3 unjudged; "
                             "4 listed mutants are not survivors")
    assert out[1:] == ["  x_f 9, 10", "  x_h 1", "logmap: no recorded run in reports/quality/mutation.json"]
    # all judged: exit code 0
    for n in ("x_f__mutmut_10", "x_f__mutmut_9", "x_h__mutmut_1"):
        del survivors[f"vicdmp.learn.stiffness.{n}"]
    (quality / "mutation.json").write_text(mutation.json.dumps({"stiffness": record}))
    assert mutation.main(["--unjudged", "stiffness"]) == 0
