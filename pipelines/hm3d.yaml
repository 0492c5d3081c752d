# HM3D v0.2 with HM3D-Semantics (the 216 annotated scenes). Set the root to your copy:
#   ltrrie build pipelines/hm3d.yaml --out build-hm3d --set scenes.0.root=/data/hm3d-v0.2/val
seed: 0
scenes:
  - root: /data/hm3d-v0.2/train   # a split folder (or the root holding train/ val/ test/ minival/)
    source: hm3d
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
