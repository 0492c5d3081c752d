"""Interchange formats: COCO, MCAP (Foxglove), COLMAP."""
