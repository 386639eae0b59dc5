"""Campaign reports: figures (Figs. 6.5-6.10), a self-contained HTML page, ``fpkit report``."""

from fpkit.report.build import ReportError, ReportResult, build_report

__all__ = ["ReportError", "ReportResult", "build_report"]
