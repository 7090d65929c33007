"""LocVLM (thesis chapter 4): coordinates as text, localisation instruction tuning of a visual LLM."""
