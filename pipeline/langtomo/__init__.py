"""LangToMo: language-conditioned pixel motion (System 2) and the policies that act on it (System 1)."""
