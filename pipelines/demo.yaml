# The demo build: runs anywhere (no download, no licence, no GPU).
# Generates HM3D- and MP3D-format demo homes into BUILD/raw/demo, then scan -> viewpoints -> render -> detect ->
# filter -> pair for each. `ltrrie build pipelines/demo.yaml --out demo-build`
seed: 0
demo:
  hm3d: 2        # HM3D v0.2 layout homes (.glb, .semantic.glb, .semantic.txt)
  mp3d: 1        # MP3D habitat layout homes (.glb, .house, _semantic.ply)
  size: small
scenes: []       # add real scan roots here, e.g. - {root: /data/hm3d/val, source: hm3d}
camera:          # the one camera: viewpoints aim with it, render takes the pictures (HSR head camera, as the paper)
  width: 640
  height: 480
  hfov_deg: 60   # habitat's default is 90
  above_floor: 1.0
  pitch_deg: 0
viewpoints:
  per_floor: 8   # viewpoints sampled per floor (x3 views); default grid: 0.5 m, robot radius 0.25 m
  # aim: nearest_framed   # aim at the nearest object that fits the picture (default nearest: the paper's rule)
render:
  backend: raycast
detect:
  detector: semantic
filter: {}       # defaults: tiny (20 px, 20 px, 200 px^2 at 640x480), clipped, occluded, artifact
pair: {}
executor:
  kind: local    # or ray (pip install 'ltrrie[ray]'); workers default to the number of cores
