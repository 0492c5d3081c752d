"""Dataset building: samples, split, export, stats, evaluation."""
