# @package _global_
# Mapping from RGB alone on the procedural world, one row per depth source and projection (conf/row/rgb_only/):
# the sensor's depth projected by max height (the paper's), the sensor's depth through the differentiable soft
# projection, and the depth a depth head predicts from the frames (model.depth=predicted, trained by the map
# loss through the soft projection plus an L1 loss on the training crops' depth; mapped and tested on predicted
# depth only). Each job trains, then tests; its metrics.json holds the map metrics and the depth error.
#   t4m-train -m experiment=rgb_only                  then    t4m-tables logs/rgb_only/multiruns/<date>
#   t4m-train -m experiment=rgb_only debug=smoke data=synthetic_tiny      (every row in a minute)
defaults:
  - override /data: synthetic_tiny
  - override /model/encoder: mit_b0
  - override /trainer: cpu

task_name: rgb_only
test: true

hydra:
  sweeper:
    params:
      row: rgb_only/sensor_maxh,rgb_only/sensor_soft,rgb_only/predicted_soft

table:
  title: "Mapping from RGB alone: depth source and projection (procedural world)"
  match: table_row
  columns:
    - {header: Depth, field: depth}
    - {header: Projection, field: projection}
    - {header: Acc, metric: test/acc}
    - {header: mIoU, metric: test/miou}
    - {header: "Depth MAE (m)", metric: test/depth_mae, percent: false, decimals: 3}
    - {header: "Depth AbsRel", metric: test/depth_absrel, percent: false, decimals: 3}
  rows:
    - {key: sensor_maxh, depth: sensor, projection: "max-height (paper)"}
    - {key: sensor_soft, depth: sensor, projection: soft}
    - {key: predicted_soft, depth: "predicted from RGB", projection: soft}
  note: "Depth error: over the test frames' pixels with sensor depth; only the predicted-depth row has one."
