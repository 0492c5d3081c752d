"""The build runner: per-environment work units, atomic outputs with markers, resume, local pool and Ray."""
