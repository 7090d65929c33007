"""Stage reports: reports/<stage>.json (DVC metrics) and reports/<stage>.md (thesis-shaped tables). The claims a
method's report makes (pipeline/report/claims.py), the per-item outcomes they are computed from
(pipeline/report/outcomes.py) and the QA trivial predictors (pipeline/report/trivial.py) are imported by their
module paths, so a stage without claims does not depend on them."""

from pipeline.report.tables import markdown_table, write_report

__all__ = ["markdown_table", "write_report"]
