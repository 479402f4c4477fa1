# @package _global_
# 360-degree panoramas against narrow frames on the procedural world, at equal pixels (conf/row/pano_vs_narrow/):
# the same kind of 4-waypoint walks seen by one 64x128 equirectangular panorama per waypoint (data=synthetic_pano,
# the encoder wrapping around horizontally) or by four 32x64 pinhole frames of 90 degrees per waypoint, turned by
# 90 degrees (the tiny_narrow world). MiT-B0 + BAM with the max-height projection; each job trains, then tests.
#   t4m-train -m experiment=pano_vs_narrow              then    t4m-tables logs/pano_vs_narrow/multiruns/<date>
#   t4m-train -m experiment=pano_vs_narrow debug=smoke data=synthetic_pano      (both rows in a minute)
defaults:
  - override /data: synthetic_pano
  - override /model/encoder: mit_b0
  - override /trainer: cpu

task_name: pano_vs_narrow
test: true

hydra:
  sweeper:
    params:
      row: pano_vs_narrow/pano,pano_vs_narrow/narrow

table:
  title: "One panorama or four narrow frames per waypoint, at equal pixels (procedural world)"
  match: table_row
  columns:
    - {header: Camera, field: camera}
    - {header: "Frames per waypoint", field: frames}
    - {header: Acc, metric: test/acc}
    - {header: mIoU, metric: test/miou}
  rows:
    - {key: pano, camera: "equirectangular 64x128, wrapped", frames: 1}
    - {key: narrow, camera: "pinhole 32x64, 90 degrees", frames: 4}
  note: "Both rows: 4 waypoints a crop, 8192 pixels per waypoint, 100x100 map cells of 5 cm; each is scored on the
    cells its own frames observe (a panorama's are more, and farther away)."
