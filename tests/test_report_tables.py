"""Tests of vicdmp.report.tables: the report's HTML tables and results page."""

from __future__ import annotations

import base64
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest

from vicdmp.errors import InputError
from vicdmp.report.tables import column_unit, table_html, write_results_html, write_table_html


class _Cells(HTMLParser):
    """Header texts, units and body cells (text, data-v) of the first table of a page."""

    def __init__(self):
        super().__init__()
        self.head, self.units, self.rows, self.imgs, self.scripts = [], [], [], [], []
        self._in, self._buf, self._attrs = None, "", {}

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag in ("th", "td"):
            self._in, self._buf, self._attrs = tag, "", a
            if tag == "td" and (not self.rows or self.rows[-1] is None):
                pass
        elif tag == "tr":
            self.rows.append([])
        elif tag == "span" and a.get("class") == "unit":
            self._in = "unit"
            self._buf_unit = ""
        elif tag == "img":
            self.imgs.append(a.get("src", ""))
        elif tag == "script":
            self.scripts.append(a.get("src"))

    def handle_data(self, data):
        if self._in == "unit":
            self._buf_unit += data
        elif self._in:
            self._buf += data

    def handle_endtag(self, tag):
        if tag == "span" and self._in == "unit":
            self.units.append(self._buf_unit.strip("()"))
            self._in = "th"
        elif tag == "th":
            self.head.append(self._buf)
            self._in = None
        elif tag == "td":
            self.rows[-1].append((self._buf, self._attrs.get("data-v"), self._attrs.get("class")))
            self._in = None


def _parse(page: str) -> _Cells:
    p = _Cells()
    p.feed(page)
    p.rows = [r for r in p.rows if r]
    return p


def test_units_come_from_the_column_names():
    assert column_unit("reach_pos_mean_mm") == "mm"
    assert column_unit("pour_ori_max_deg") == "deg"
    assert column_unit("tank_needed_j") == "J"
    assert column_unit("peak_torque_nm") == "N·m"
    assert column_unit("peak_contact_n") == "N"
    assert column_unit("k_rate_max_trans") == "N/m/s"
    assert column_unit("success_rate_lo") == "fraction" and column_unit("reach_pos_mean_mm_hi") == "mm"
    assert column_unit("scenario") is None and column_unit("trials") is None


def test_table_page_holds_every_value_with_sort_keys_and_units():
    df = pd.DataFrame({"scenario": ["b", "a"], "trials": [3, 3], "success": [True, False],
                       "reach_pos_mean_mm": [10.56789, np.nan]})
    page = table_html(df, "T", "caption <b>")
    p = _parse(page)
    assert p.head == ["scenario", "trials", "success", "reach_pos_mean_mm"]
    assert p.units == ["mm"]
    assert p.rows[0] == [("b", "b", ""), ("3", "3", "num"), ("yes", "1", "ok"), ("10.57", "10.56789", "num")]
    assert p.rows[1][2] == ("no", "0", "fail") and p.rows[1][3] == ("–", "", "num")
    assert "caption &lt;b&gt;" in page  # text is escaped
    assert p.scripts == [None]  # one inline script (the sorting), nothing from the network
    assert 'addEventListener("click"' in page


def test_csv_to_html_and_a_bad_csv_is_named(tmp_path):
    csv = tmp_path / "summary.csv"
    pd.DataFrame({"experiment": ["E1"], "pour_pos_mean_mm": [5.5]}).to_csv(csv, index=False)
    write_table_html(csv, tmp_path / "summary.html", "Summary")
    assert _parse((tmp_path / "summary.html").read_text()).rows == [[("E1", "E1", ""), ("5.5", "5.5", "num")]]
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match="empty.csv: expected a CSV table"):
        write_table_html(tmp_path / "empty.csv", tmp_path / "x.html", "x")
    assert not (tmp_path / "x.html").exists()


def test_results_page_puts_summary_paper_criterion_and_figures_together(tmp_path):
    csv = tmp_path / "summary.csv"
    pd.DataFrame({"experiment": ["E3", "E3"], "scenario": ["s1", "s2"], "cup": ["left", "middle"],
                  "successes": [0, 3], "trials": [3, 3], "success_rate": [0.0, 1.0],
                  "paper": ["1 of 9 pours succeeded", "all pours succeeded"]}).to_csv(csv, index=False)
    png = tmp_path / "f.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\nfake")
    out = tmp_path / "results.html"
    write_results_html(csv, {"E3": (png, "caption")}, "A pour succeeds when X.", out)
    page = out.read_text()
    p = _parse(page)
    assert p.head[:4] == ["experiment", "scenario", "cup", "pours ok"] and p.head[-1] == "paper"
    assert [r[3][0] for r in p.rows] == ["0/3", "3/3"]
    assert [r[-1][0] for r in p.rows] == ["1 of 9 pours succeeded", "all pours succeeded"]
    assert "A pour succeeds when X." in page
    assert p.imgs == ["data:image/png;base64," + base64.b64encode(png.read_bytes()).decode()]
    with pytest.raises(InputError, match="missing.png: expected the figure 'E1'"):
        write_results_html(csv, {"E1": (tmp_path / "missing.png", "")}, "c", tmp_path / "r2.html")
    with pytest.raises(InputError, match=r"summary: missing columns \['paper'\]"):
        pd.DataFrame({"experiment": ["E1"], "scenario": ["a"], "successes": [1], "trials": [1]}).to_csv(csv, index=False)
        write_results_html(csv, {}, "c", tmp_path / "r3.html")
