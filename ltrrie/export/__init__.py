"""Exporters: dataset formats (jsonl, lab, hf, webdataset, croissant), COCO, MCAP, COLMAP."""
