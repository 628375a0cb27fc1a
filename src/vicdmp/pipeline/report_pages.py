"""Rule `report_pages`: the CSV tables as sortable HTML pages and the results page of the report."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping

from vicdmp.report.tables import success_criterion, write_results_html, write_table_html

log = logging.getLogger(__name__)

#: What each table page says under its heading.
TABLE_CAPTIONS = {
    "rollouts": ("Every rollout", "One row per rollout: identity, status, pour outcome and reason, liquid in the "
                 "target cup, tracking errors per phase, torques, contacts, stiffness rates, passivity."),
    "summary": ("Success summary beside the paper", "One row per scenario: successful pours of the trials, mean "
                "tracking errors, and the outcome the paper reports for that condition."),
    "damping": ("Damping rules", "Every rollout grouped by damping rule and bottle: how many diverged, worst "
                "errors, peak torque and saturated steps."),
}


def run(tables: Mapping[str, tuple[str | os.PathLike, str | os.PathLike]], summary_csv: str | os.PathLike,
        figures: Mapping[str, tuple[str | os.PathLike, str]], config: Mapping, out_results: str | os.PathLike) -> None:
    """Write each table (name -> (csv, html)) as HTML, and the results page.

    ``config`` needs ``scene.cup`` (and ``outcome`` if the criterion is graded)
    for the success criterion; ``figures`` maps a heading to (png, caption).
    """
    for name, (csv_path, html_path) in tables.items():
        title, caption = TABLE_CAPTIONS.get(name, (name, ""))
        write_table_html(csv_path, html_path, title, caption)
    write_results_html(summary_csv, figures, success_criterion(config), out_results)
    log.info("report pages: %d tables, results with %d figures", len(tables), len(figures))
