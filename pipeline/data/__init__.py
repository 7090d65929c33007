"""Fixture data: the procedural shapes world and MetaWorld expert demos (DESIGN.md §5)."""
