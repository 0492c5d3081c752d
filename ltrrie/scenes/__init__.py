"""Scene sources: hm3d, mp3d, generic (any trimesh mesh), demo (procedural generator); robot logs in ingest."""
