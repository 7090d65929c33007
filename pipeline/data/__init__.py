"""Fixture data: the procedural shapes world and MetaWorld expert demos (docs/design.md §5)."""
