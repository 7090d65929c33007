"""Action concept spaces of LSS (thesis §3.2.2, §3.2.6, §3.5.1): category and description basis vectors."""
