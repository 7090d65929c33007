"""Stage reports: reports/<stage>.json (DVC metrics) and reports/<stage>.md (thesis-shaped tables), the claims every
method's report makes (pipeline/report/claims.py) and the per-item outcomes they are computed from
(pipeline/report/outcomes.py)."""

from pipeline.report.claims import claim_from_outcomes, claims_markdown
from pipeline.report.outcomes import concat_outcomes, outcome_rows, outcomes_path, write_outcomes
from pipeline.report.tables import markdown_table, write_report

__all__ = ["claim_from_outcomes", "claims_markdown", "concat_outcomes", "markdown_table", "outcome_rows",
           "outcomes_path", "write_outcomes", "write_report"]
