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
