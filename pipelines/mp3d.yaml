# Matterport3D (habitat layout <root>/<scan>/ or the original v1/scans/<scan>/). Set the root to your copy:
#   ltrrie build pipelines/mp3d.yaml --out build-mp3d --set scenes.0.root=/data/mp3d
seed: 0
scenes:
  - root: /data/mp3d
    source: mp3d
camera:          # the one camera: viewpoints aim with it, render takes the pictures (HSR head camera, as the paper)
  width: 640
  height: 480
  hfov_deg: 60   # habitat's default is 90
  above_floor: 1.0
  pitch_deg: 0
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
