"""Stage reports: reports/<stage>.json (DVC metrics) and reports/<stage>.md (thesis-shaped tables)."""

from pipeline.report.tables import markdown_table, write_report

__all__ = ["markdown_table", "write_report"]
