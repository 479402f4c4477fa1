# @package _global_
# Table 1 of the paper: allocentric semantic mapping on Matterport3D, whole floors of the test split, one row per
# pipeline (conf/row/table1/): Seg. GT -> Proj., Proj. -> Seg., Seg. -> Proj. (winner and label vote), SMNet's
# two-stage offline features, one-stage Trans4Map (MiT-B2 + BAM). Each job trains (100 epochs, the published
# recipe, 20 frames a crop), then maps every test floor; its metrics.json holds the test numbers (test/...).
#   t4m-train -m experiment=table1_mp3d                 then    t4m-tables logs/table1_mp3d/multiruns/<date>
#   t4m-train -m experiment=table1_mp3d debug=smoke     (every row in minutes on a CPU, on the fixture)
# Pre-trained weights are local files under paths.weights_dir (conf/model/pretrain/). Also runs with
# data=mp3d_fixture, data=synthetic_paper (no whole floors there: the test uses the val crops).
defaults:
  - override /data: mp3d
  - override /trainer: gpu
  - override /model/optim: paper

task_name: table1_mp3d
test: true
data:
  frames: 20
  batch_size: 1
trainer:
  max_epochs: 100

hydra:
  sweeper:
    params:
      row: table1/seg_gt_proj,table1/proj_seg,table1/seg_proj,table1/seg_proj_vote,table1/smnet,table1/trans4map

table:
  title: "Table 1: allocentric semantic mapping on Matterport3D (whole floors, test split)"
  match: table_row
  columns:
    - {header: Method, field: method}
    - {header: Acc, metric: test/acc}
    - {header: mRecall, metric: test/mrecall}
    - {header: mPrecision, metric: test/mprecision}
    - {header: mIoU, metric: test/miou}
    - {header: mBF1, metric: test/mbf1}
  rows:
    - {key: seg_gt_proj, method: "Seg. GT → Proj.", paper: [89.49, 73.73, 74.58, 59.73, 54.05]}
    - {key: proj_seg, method: "Two-stage Proj. → Seg.", paper: [83.18, 27.32, 35.30, 19.96, 17.33]}
    - {key: seg_proj, method: "Two-stage Seg. → Proj.", paper: [88.06, 40.53, 58.92, 32.76, 33.21]}
    - key: seg_proj_vote
      method: "Two-stage Seg. → Proj., label vote (paper: Semantic SLAM)"
      paper: [85.17, 37.51, 51.54, 28.11, 31.05]
    - {key: smnet, method: "Two-stage SMNet", paper: [88.14, 47.49, 58.27, 36.77, 37.02]}
    - {key: smnet, method: "Two-stage SMNet † (the paper's rerun)", paper: [89.14, 46.34, 56.98, 36.16, 35.95]}
    - {key: trans4map, method: "One-stage Trans4Map", paper: [89.02, 54.50, 56.20, 40.02, 41.11]}
  note: >-
    The two SMNet rows are the same t4m run (SMNet's published numbers and the paper's rerun). The Semantic SLAM
    row of the paper is stood in for by label-histogram fusion of the Seg. → Proj. segmenter's labels.
