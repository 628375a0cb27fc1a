"""The tables and the results page of the Snakemake report, as self-contained HTML.

Snakemake's report shows images, HTML and PDF inline but only offers CSV files
for download, so every CSV table is also written as an HTML page
(:func:`table_html`): sortable by a click on a column header, the unit of each
column in its header (:func:`column_unit`), numbers right-aligned. The results
page (:func:`results_html`) puts the summary table beside the paper's outcomes,
the success criterion and the key figures (embedded as PNG data) on one page.
No script or style is loaded from the network.
"""

from __future__ import annotations

import base64
import html
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from vicdmp.errors import InputError
from vicdmp.fileio import atomic_path

__all__ = ["column_unit", "table_html", "write_table_html", "results_html", "write_results_html", "UNITS", "success_criterion"]

#: Units of columns by exact name (checked first), then by name suffix.
UNITS: dict[str, str] = {
    "fraction_in_target": "fraction",
    "success_rate": "fraction",
    "bottle_mass_kg": "kg",
    "k_rate_max_trans": "N/m/s",
    "k_rate_max_rot": "N·m/rad/s",
    "peak_torque_nm": "N·m",
    "peak_contact_n": "N",
    "step_cost_us": "µs",
    "sim_time_s": "s",
    "n_saturated": "steps",
    "power_injected_max_w": "W",
}
_SUFFIX_UNITS = (("_mm", "mm"), ("_deg", "deg"), ("_j", "J"), ("_w", "W"), ("_nm", "N·m"), ("_n", "N"),
                 ("_kg", "kg"), ("_s", "s"), ("_us", "µs"), ("_rate", "fraction"))


def column_unit(name: str) -> str | None:
    """Unit of a table column from its name (``reach_pos_mean_mm`` -> mm), None if it has none.

    Interval columns ``<metric>_lo`` / ``_hi`` take their metric's unit.
    """
    base = name[:-3] if name.endswith(("_lo", "_hi")) else name
    if base in UNITS:
        return UNITS[base]
    for suffix, unit in _SUFFIX_UNITS:
        if base.endswith(suffix):
            return unit
    return None


_STYLE = """
body { font: 13px/1.4 system-ui, -apple-system, "Segoe UI", sans-serif; margin: 12px; color: #222; }
h1 { font-size: 18px; margin: 0 0 6px; } h2 { font-size: 15px; margin: 18px 0 6px; }
p.caption { max-width: 70em; color: #444; }
table.data { border-collapse: collapse; font-variant-numeric: tabular-nums; }
table.data th, table.data td { border: 1px solid #ccc; padding: 3px 6px; white-space: nowrap; }
table.data td.text { white-space: normal; min-width: 22em; }
table.data th { background: #f0f0f0; position: sticky; top: 0; cursor: pointer; vertical-align: bottom; }
table.data th .unit { display: block; font-weight: normal; color: #666; font-size: 11px; }
table.data th.asc::after { content: " ▲"; } table.data th.desc::after { content: " ▼"; }
table.data td.num { text-align: right; } table.data tr:nth-child(even) td { background: #fafafa; }
td.ok { color: #176b17; font-weight: 600; } td.fail { color: #b01c1c; font-weight: 600; }
figure { margin: 10px 0 18px; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #444; max-width: 70em; }
"""

_SORT_JS = """
document.querySelectorAll("table.data").forEach(function (table) {
  table.querySelectorAll("th").forEach(function (th, col) {
    th.title = "sort by this column";
    th.addEventListener("click", function () {
      var asc = !th.classList.contains("asc");
      table.querySelectorAll("th").forEach(function (h) { h.classList.remove("asc", "desc"); });
      th.classList.add(asc ? "asc" : "desc");
      var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = a.cells[col].dataset.v, y = b.cells[col].dataset.v;
        var nx = parseFloat(x), ny = parseFloat(y);
        var c = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : x.localeCompare(y);
        return asc ? c : -c;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def _cell(value) -> tuple[str, str, str]:
    """(shown text, sort key, css class) of one value."""
    if isinstance(value, (bool, np.bool_)):
        return ("yes" if value else "no"), ("1" if value else "0"), ("ok" if value else "fail")
    if isinstance(value, (int, np.integer)):
        return f"{int(value)}", f"{int(value)}", "num"
    if isinstance(value, (float, np.floating)):
        if not np.isfinite(value):
            return "–", "", "num"
        v = float(value)
        text = f"{v:.4g}" if abs(v) < 1e5 else f"{v:.3e}"
        return text, repr(v), "num"
    text = "" if value is None else str(value)
    return text, text, "text" if len(text) > 30 else ""


def table_html(df: pd.DataFrame, title: str, caption: str = "", units: Mapping[str, str] | None = None) -> str:
    """One table as a self-contained, sortable HTML page with units in the header.

    Parameters
    ----------
    df : DataFrame
        The table.
    title : str
        Page heading.
    caption : str
        Paragraph under the heading (plain text).
    units : mapping, optional
        Column -> unit, overriding :func:`column_unit`.
    """
    if not isinstance(df, pd.DataFrame):
        raise InputError(f"table_html: expected a pandas DataFrame, got {type(df).__name__}")
    return _page(title, [f"<h1>{html.escape(title)}</h1>",
                         f'<p class="caption">{html.escape(caption)}</p>' if caption else "",
                         _table(df, units)])


def _table(df: pd.DataFrame, units: Mapping[str, str] | None = None) -> str:
    units = dict(units or {})
    head = []
    for c in df.columns:
        unit = units.get(c, column_unit(str(c)))
        head.append(f"<th>{html.escape(str(c))}" + (f'<span class="unit">({html.escape(unit)})</span>' if unit else "")
                    + "</th>")
    rows = []
    for rec in df.itertuples(index=False, name=None):
        cells = []
        for v in rec:
            text, key, cls = _cell(v)
            cells.append(f'<td class="{cls}" data-v="{html.escape(key, quote=True)}">{html.escape(text)}</td>')
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return (f'<table class="data"><thead><tr>{"".join(head)}</tr></thead>'
            f'<tbody>\n{chr(10).join(rows)}\n</tbody></table>')


def _page(title: str, parts: Sequence[str]) -> str:
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>\n"
            + "\n".join(p for p in parts if p) + f"\n<script>{_SORT_JS}</script>\n</body></html>\n")


def _read_csv(path: str | os.PathLike) -> pd.DataFrame:
    try:
        return pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise InputError(f"{path}: expected a CSV table, could not read it ({exc})") from exc


def write_table_html(csv_path: str | os.PathLike, out_path: str | os.PathLike, title: str, caption: str = "") -> None:
    """The CSV table at ``csv_path`` as the HTML page ``out_path`` (written atomically)."""
    page = table_html(_read_csv(csv_path), title, caption)
    with atomic_path(out_path) as tmp:
        Path(tmp).write_text(page, encoding="utf-8")


#: Columns of the summary shown on the results page, in order (those present).
RESULT_COLUMNS = ("experiment", "scenario", "cup", "bottle", "mode", "goal_scaling", "damping", "successes", "trials",
                  "success_rate", "success_rate_lo", "success_rate_hi", "reach_pos_mean_mm", "pour_pos_mean_mm",
                  "pour_ori_mean_deg", "paper")


def results_html(summary: pd.DataFrame, figures: Mapping[str, tuple[str | os.PathLike, str]], criterion: str,
                 title: str = "Results: the paper's experiments in simulation") -> str:
    """The results page: summary beside the paper's outcomes, the success criterion, the key figures.

    Parameters
    ----------
    summary : DataFrame
        summary.csv (one row per scenario; ``paper`` is the paper's outcome).
    figures : mapping
        Heading -> (PNG path, caption); embedded as data URIs.
    criterion : str
        The success criterion in words.
    """
    missing = [c for c in ("experiment", "scenario", "successes", "trials", "paper") if c not in summary.columns]
    if missing:
        raise InputError(f"summary: missing columns {missing}; has {list(summary.columns)}")
    cols = [c for c in RESULT_COLUMNS if c in summary.columns]
    table = summary[cols].copy()
    table.insert(cols.index("successes"), "pours ok", [f"{int(k)}/{int(n)}" for k, n in
                                                       zip(summary["successes"], summary["trials"])])
    table = table.drop(columns=["successes", "trials"])
    parts = [f"<h1>{html.escape(title)}</h1>",
             f'<p class="caption"><b>Success criterion.</b> {html.escape(criterion)} '
             "Errors are means over the trials of the true TCP pose error in the reach and pour phases. "
             "Click a column header to sort.</p>",
             "<h2>Outcome per scenario, beside the paper's</h2>", _table(table)]
    for heading, (png, caption) in figures.items():
        data = base64.b64encode(Path(png).read_bytes()).decode("ascii")
        parts.append(f"<h2>{html.escape(heading)}</h2><figure><img alt=\"{html.escape(heading)}\" "
                     f"src=\"data:image/png;base64,{data}\"><figcaption>{html.escape(caption)}</figcaption></figure>")
    return _page(title, parts)


def write_results_html(summary_csv: str | os.PathLike, figures: Mapping[str, tuple[str | os.PathLike, str]],
                       criterion: str, out_path: str | os.PathLike) -> None:
    """Write :func:`results_html` of ``summary_csv`` to ``out_path`` (atomically)."""
    for heading, (png, _) in figures.items():
        if not Path(png).is_file():
            raise InputError(f"{png}: expected the figure {heading!r} (PNG), not found")
    page = results_html(_read_csv(summary_csv), figures, criterion)
    with atomic_path(out_path) as tmp:
        Path(tmp).write_text(page, encoding="utf-8")


def success_criterion(config: Mapping) -> str:
    """The success criterion of a pour in words, with its numbers from the config.

    Reads ``experiments.success`` (the graded criterion of
    :func:`vicdmp.report.criterion.pour_success`: spill tolerance and contact-force
    threshold); the opening is the cup's ``radius − wall`` of ``scene.cup``.
    """
    cup = config["scene"]["cup"]
    opening_mm = 1e3 * (float(cup["radius"]) - float(cup["wall"]))
    success = config["experiments"]["success"]
    return (f"A pour succeeds when liquid left the bottle, at most {100.0 * float(success['spill_tolerance']):g} % "
            f"of the poured volume landed outside the target cup's opening (radius {opening_mm:g} mm) and no "
            f"bottle–cup or bottle–table contact force exceeded {float(success['contact_force_max']):g} N.")
