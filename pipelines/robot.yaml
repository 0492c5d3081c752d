# Real environments: a robot's ROS 2 MCAP log, a folder of photos (poses by pycolmap), a COLMAP model. Each is
# ingested into BUILD/scenes/<env>/ in place of scan -> viewpoints -> render (its kept frames are the views), then
# detect -> filter -> pair as for scanned homes. Set your paths, e.g.
#   ltrrie build pipelines/robot.yaml --out build-robot --set robot.0.path=/data/logs/run1.mcap
seed: 0
robot:
  - kind: mcap
    path: /data/logs/run1.mcap
    env: lab-run1
    options: {min_translation: 0.3, min_rotation: 15, blur_threshold: 30}   # keyframes, as `ltrrie ingest mcap`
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
