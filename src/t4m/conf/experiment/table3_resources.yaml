# @package _global_
# Table 3 of the paper: training resources of the two-stage (SMNet: frozen RedNet features stored on disk, GRU +
# decoder trained on them) and the one-stage pipeline (Trans4Map MiT-B2 + BAM end to end), the Table 1 rows.
# Every run records storage, train and data-loading time per epoch, peak RAM (and GPU memory), #params
# (metrics.json resources/...); t4m-tables prints the table, the Change row, and the figures extrapolated to the
# full Matterport3D training set (formula under the table).
#   t4m-train -m experiment=table3_resources            then    t4m-tables logs/table3_resources/multiruns/<date>
defaults:
  - table1_mp3d
  - _self_

task_name: table3_resources

hydra:
  sweeper:
    params:
      row: table1/smnet,table1/trans4map

table:
  kind: resources
  title: "Table 3: training resources of the two-stage and the one-stage pipeline"
  match: table_row
  rows:
    - {key: smnet, method: Two-stage, paper: [2.5, 6.00, 2.00, 256, 83.9, 36.77]}
    - {key: trans4map, method: One-stage, paper: [0, 0.33, 0.01, 18, 27.5, 40.88]}
  change: [-100.0, -94.5, -99.5, -93.0, -67.2, 11.2]
  note: >-
    The paper's one-stage #Param is MiT-B2's (27.5 M) and its mIoU MiT-B4's with 20 frames (40.88, Table 6);
    t4m's one-stage row is MiT-B2 for both.
