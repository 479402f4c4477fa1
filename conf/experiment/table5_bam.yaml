# @package _global_
# Table 5 of the paper (ablation of the BAM): the eight memory structures on MiT-B4 with 4 frames.
#   t4m-train -m experiment=table5_bam      then      t4m-tables logs/table5_bam/multiruns/<date>
defaults:
  - override /data: synthetic_paper
  - override /model/backbone: mit_b4
  - override /trainer: gpu
  - override /model/optim: paper

task_name: table5_bam
data:
  frames: 4

hydra:
  sweeper:
    params:
      model/memory: gru,gru_conv,gru_2cells,bigru_concat,bigru_gmlp_concat,bigru_gmlp_conv,bigru_2cells_conv,bam

table:
  title: "Table 5: Ablation study of the BAM in Trans4Map. Methods are based on MiT-B4 and four sampling points."
  columns:
    - header: ""
      config: model.memory.name
      labels:
        gru: "GRU (SMNet)"
        gru_conv: "GRU + Conv"
        gru_2cells: "GRU + 2 GRUCells"
        bigru_concat: "BiGRU + Concatenate"
        bigru_gmlp_concat: "BiGRU + gMLP + Concatenate"
        bigru_gmlp_conv: "BiGRU + gMLP + Conv Fusion"
        bigru_2cells_conv: "BiGRU + 2 GRUCells + Conv Fusion"
        bam: "BiGRU + Conv Fusion (our BAM)"
    - header: mIoU
      metric: miou
