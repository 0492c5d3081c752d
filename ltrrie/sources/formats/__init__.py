"""Readers of the scene file formats (glTF, PLY, .house, Basis)."""
