"""Stage `boxes`: pseudo-boxes, absent categories and static objects of the fixture videos (thesis §4.2.4,
§4.5.3, §4.5.4)."""
