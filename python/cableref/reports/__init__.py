"""Reports of a run, read back from its ``log.jsonl`` (so a report can be rendered again at any
time: ``cableref report RUN_DIR``), and eq. (16) over several demo runs.

By job: :mod:`.run` reads the log (:class:`RunData`, the per-iteration table), :mod:`.summary`
builds ``summary.json`` and writes the three files, :mod:`.plot` draws the convergence plot (the
paper's Fig. 8), :mod:`.html` the self-contained ``report.html``, :mod:`.eq16` the paper's
eq. (16). Runs that were not demos have no ground truth (the demo, target, perturbed and summary
events): their reports have no eq. (16) section. Units: mm and degrees, as the paper's.
"""

from cableref.reports.eq16 import PAPER_EQ16, eq16_rich_table, eq16_stats, format_eq16
from cableref.reports.run import (
    LOG_NAME,
    TIME_PHASES,
    RunData,
    describe_step,
    iteration_rows,
    load_run,
    time_totals,
)
from cableref.reports.summary import (
    HTML_NAME,
    PNG_NAME,
    SUMMARY_NAME,
    build_summary,
    write_report,
)

__all__ = [
    "HTML_NAME",
    "LOG_NAME",
    "PAPER_EQ16",
    "PNG_NAME",
    "SUMMARY_NAME",
    "TIME_PHASES",
    "RunData",
    "build_summary",
    "describe_step",
    "eq16_rich_table",
    "eq16_stats",
    "format_eq16",
    "iteration_rows",
    "load_run",
    "time_totals",
    "write_report",
]
