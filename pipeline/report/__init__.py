"""Stage reports: reports/<stage>.json (DVC metrics) and reports/<stage>.md (thesis-shaped tables), and the claims
schema every method's report uses (pipeline/report/claims.py)."""

from pipeline.report.claims import claims_markdown, make_claim
from pipeline.report.tables import markdown_table, write_report

__all__ = ["claims_markdown", "make_claim", "markdown_table", "write_report"]
