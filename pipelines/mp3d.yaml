# Matterport3D (habitat layout <root>/<scan>/ or the original v1/scans/<scan>/). Set the root to your copy:
#   ltrrie build pipelines/mp3d.yaml --out build-mp3d --set scenes.0.root=/data/mp3d
seed: 0
scenes:
  - root: /data/mp3d
    source: mp3d
viewpoints:
  per_floor: 20  # viewpoints sampled per floor with the run seed (x3 views each)
render:
  backend: raycast
detect:
  detector: semantic
filter: {}
pair: {}
executor:
  kind: local
