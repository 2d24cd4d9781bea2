"""The ``report`` stage: an HTML page with PNG figures and CSV tables (see :mod:`.build`)."""

from pipeline.report.build import ReportResult, collect_inputs, run_report

__all__ = ["ReportResult", "collect_inputs", "run_report"]
