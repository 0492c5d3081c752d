"""The per-environment stages: scan, viewpoints, render, detect, filter, pair (and preview)."""
