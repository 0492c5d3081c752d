# Real environments: a robot's log (ROS 2 MCAP, ROS 1 bag, ROS 2 bag folder), a folder of photos (poses by
# pycolmap), a COLMAP model. Each is ingested into BUILD/scenes/<env>/ in place of scan -> viewpoints -> render (its
# kept frames are the views), then detect -> filter -> pair as for scanned homes. Set your paths, e.g.
#   ltrrie build pipelines/robot.yaml --out build-robot --set robot.0.path=/data/logs/run1.mcap
seed: 0
robot:
  - kind: mcap
    path: /data/logs/run1.mcap
    env: lab-run1
    options: {min_translation: 0.3, min_rotation: 15, blur_threshold: 30}   # keyframes, as `ltrrie ingest mcap`
  # - {kind: rosbag, path: /data/logs/hsr_run2.bag, env: lab-run2}   # a ROS 1 bag (HSR's topics by default)
  # - {kind: rosbag, path: [/data/logs/run3_0.bag, /data/logs/run3_1.bag], env: lab-run3}   # split files
  # - {kind: rosbag, path: /data/logs/run4, env: lab-run4}   # a ROS 2 bag folder (sqlite3 or mcap storage)
  # - {kind: photos, path: /data/photos/kitchen, env: kitchen, options: {scale: 1.0}}
  # - {kind: colmap, path: /data/kitchen/sparse/0, images: /data/kitchen/images, env: kitchen-colmap}
detect:
  detector: owlv2                      # a real room has no labels: an open-vocabulary detector with local weights
  options: {model: /models/owlv2-base-patch16-ensemble}
  # or boxes computed elsewhere: {detector: coco-json, options: {results: /data/detic_results.json}}
filter: {}
pair: {}
executor:
  kind: local
