# HM3D v0.2, with or without HM3D-Semantics: most HM3D scenes have no object labels (181 of the 900 train/val
# scenes have them). Scenes with labels aim at their objects and take the `semantic` detector; the others aim at the
# things standing in the room (found from the geometry) and take detect.unlabeled, whose boxes get 3D instances.
# Set the root to your copy:
#   ltrrie build pipelines/hm3d.yaml --out build-hm3d --set scenes.0.root=/data/hm3d-v0.2/val
# e.g. with Detic's boxes of the unlabelled scenes (a COCO results file over BUILD's images):
#   --set detect.unlabeled=coco-json --set detect.unlabeled_options.results=/data/detic-build-hm3d.json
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
  aim_source: auto  # labelled objects where a floor has them, else geometric segments (segments.jsonl)
render:
  backend: raycast
detect:
  detector: auto     # semantic where the scene has labels, else `unlabeled`
  unlabeled: owlv2   # boxes-only: owlv2 (local weights), coco-json (Detic), a plug-in
  # unlabeled_options: {model: /path/to/owlv2}
filter: {}
pair: {}
executor:
  kind: local
