"""MVU (thesis chapter 5): object-centric video information from detections and tracks."""
