"""Real environments: robot logs (MCAP, ROS 2 or Foxglove), photo folders posed by pycolmap, existing COLMAP models.

Each writes ``BUILD/scenes/<env>/`` exactly like a rendered environment (scene.json with source ``robot``,
views.jsonl, images/, optional depth/), so detect -> filter -> pair -> annotate work unchanged.
"""
