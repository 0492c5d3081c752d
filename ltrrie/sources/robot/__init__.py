"""Real environments: robot logs (MCAP, ROS 2 or Foxglove; ROS 1 bags and ROS 2 bag folders), photo folders posed by
pycolmap, existing COLMAP models.

Each writes ``BUILD/scenes/<env>/`` exactly like a rendered environment (scene.json with source ``robot``,
views.jsonl, images/, optional depth/), so detect -> filter -> pair -> annotate work unchanged. The ingesters are
plug-ins found by name (:data:`INGESTERS`; what one is: :mod:`ltrrie.sources.robot.ingester`): built in ``mcap``,
``rosbag``, ``photos``, ``colmap``, plus any registered under the entry-point group ``ltrrie.ingesters``.
"""
from ltrrie.core.plugins import Registry

INGESTERS = Registry("ingester", "ltrrie.ingesters", {
    "mcap": "ltrrie.sources.robot.mcap_ros2:McapIngester",
    "rosbag": "ltrrie.sources.robot.rosbag:RosbagIngester",
    "photos": "ltrrie.sources.robot.photos:PhotosIngester",
    "colmap": "ltrrie.sources.robot.colmap:ColmapIngester",
}, requires=("ingest",))
