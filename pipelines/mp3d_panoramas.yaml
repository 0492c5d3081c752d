# Matterport3D as the Matterport3DSimulator sees it (the lab's MP3D images): the skybox photos of each scan's
# connectivity panoramas, the 36 discretized views (here the paper's three per viewpoint), boxes from the
# segmentation mesh or REVERIE. Set the scans and the simulator's connectivity/ folder:
#   ltrrie build pipelines/mp3d_panoramas.yaml --out build-mp3d-panoramas \
#     --set scenes.0.root=/data/Matterport3DSimulator/data/v1/scans \
#     --set scenes.0.connectivity=/data/Matterport3DSimulator/connectivity
# REVERIE's boxes instead of the mesh's: --set detect.detector=reverie-bboxes --set detect.options.file=/data/BBoxes.json
seed: 0
scenes:
  - root: /data/Matterport3DSimulator/data/v1/scans
    source: mp3d-panoramas
    connectivity: /data/Matterport3DSimulator/connectivity
render:
  backend: skybox
  options:
    views: aimed        # aimed (3 per viewpoint) | level (12) | all (36)
    instances: auto     # ids ray cast from house_segmentations/<scan>.ply
    depth_from_mesh: false
detect:
  detector: semantic
filter: {}
pair: {}
executor:
  kind: local
