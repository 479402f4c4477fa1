# @package _global_
# Table 2 of the paper: the Table 1 pipelines, trained on Matterport3D, tested on Replica's whole floors
# (fireplace, label 5, left out of every mean; room_2 left out as published). Evaluate the checkpoints a finished
# Table 1 sweep wrote (each job takes the checkpoint of its row and only tests):
#   t4m-train -m experiment=table2_replica weights_from=logs/table1_mp3d/multiruns/<date>
# or train every row anew and test it on Replica (t4m-train -m experiment=table2_replica); then
#   t4m-tables logs/table2_replica/multiruns/<date>
# Replica's scenes are read from paths.replica_dir (data/replica; debug=smoke uses the fixture's floors).
defaults:
  - table1_mp3d
  - /data@test_data: replica
  - _self_

task_name: table2_replica
test_data:
  resolution: ${data.resolution}   # the test maps at the resolution the models were trained with
  map_size: ${data.map_size}
  exclude_labels: [5]

hydra:
  sweeper:
    params:
      row: table1/seg_gt_proj,table1/seg_proj,table1/seg_proj_vote,table1/smnet,table1/trans4map

table:
  title: "Table 2: allocentric semantic mapping on Replica (trained on Matterport3D; whole floors)"
  match: table_row
  columns:
    - {header: Method, field: method}
    - {header: Acc, metric: test/acc}
    - {header: mRecall, metric: test/mrecall}
    - {header: mPrecision, metric: test/mprecision}
    - {header: mIoU, metric: test/miou}
    - {header: mBF1, metric: test/mbf1}
  rows:
    - {key: seg_gt_proj, method: "Seg. GT → Proj.", paper: [96.83, 83.84, 94.05, 79.76, 86.89]}
    - {key: seg_proj, method: "Two-stage Seg. → Proj.", paper: [88.61, 48.11, 65.20, 40.77, 45.86]}
    - key: seg_proj_vote
      method: "Two-stage Seg. → Proj., label vote (paper: Semantic SLAM)"
      paper: [88.30, 45.80, 62.41, 37.99, 46.71]
    - {key: smnet, method: "Two-stage SMNet", paper: [89.26, 53.37, 64.81, 43.12, 45.18]}
    - {key: smnet, method: "Two-stage SMNet † (the paper's rerun)", paper: [87.69, 58.88, 34.85, 27.68, 42.67]}
    - {key: trans4map, method: "One-stage Trans4Map", paper: [86.19, 65.27, 34.91, 29.15, 48.66]}
  note: >-
    Fireplace (label 5) is left out of every mean. The paper's last two rows were evaluated on the partly
    available Replica data, the others on SMNet's full Replica data; t4m evaluates every row on the same scenes.
