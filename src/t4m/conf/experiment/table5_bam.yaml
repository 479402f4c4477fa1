# @package _global_
# Table 5 of the paper (ablation of the BAM): the eight memory structures on MiT-B4 (ADE20K pre-training) with
# 4 frames, trained then tested on Matterport3D's whole floors.
#   t4m-train -m experiment=table5_bam      then      t4m-tables logs/table5_bam/multiruns/<date>
# debug=smoke: every row in minutes on a CPU; data=synthetic_paper: the embedded world at paper size.
defaults:
  - override /data: mp3d
  - override /model/encoder: mit_b4
  - override /model/pretrain: ade20k
  - override /trainer: gpu
  - override /model/optim: paper

task_name: table5_bam
test: true
data:
  frames: 4
  batch_size: 1

hydra:
  sweeper:
    params:
      model/memory: gru,gru_conv,gru_2cells,bigru_concat,bigru_gmlp_concat,bigru_gmlp_conv,bigru_2cells_conv,bam

table:
  title: "Table 5: Ablation study of the BAM in Trans4Map. Methods are based on MiT-B4 and four sampling points."
  match: model.memory.name
  columns:
    - {header: "", field: n}
    - {header: Method, field: method}
    - {header: mIoU, metric: test/miou}
  rows:
    - {key: gru, n: "", method: "GRU (SMNet)", paper: [36.77]}
    - {key: gru_conv, n: ①, method: "GRU + Conv", paper: [37.86]}
    - {key: gru_2cells, n: ②, method: "GRU + 2 GRUCells", paper: [37.67]}
    - {key: bigru_concat, n: ③, method: "BiGRU + Concatenate", paper: [36.73]}
    - {key: bigru_gmlp_concat, n: ④, method: "BiGRU + gMLP + Concatenate", paper: [37.49]}
    - {key: bigru_gmlp_conv, n: ⑤, method: "BiGRU + gMLP + Conv Fusion", paper: [40.15]}
    - {key: bigru_2cells_conv, n: ⑥, method: "BiGRU + 2 GRUCells + Conv Fusion", paper: [40.00]}
    - {key: bam, n: ⑦, method: "BiGRU + Conv Fusion (our BAM)", paper: [40.44]}
