# @package _global_
# Table 6 of the paper: Trans4Map (BAM) with MiT-B2 / B3 / B4, pre-trained on ImageNet, ADE20K or SUN-RGBD
# (local weight files, conf/model/pretrain/), 4 or 20 frames a crop, RGB or RGB-D; nine rows (conf/row/table6/),
# each trained then tested on Matterport3D's whole floors.
#   t4m-train -m experiment=table6_sources              then    t4m-tables logs/table6_sources/multiruns/<date>
defaults:
  - override /data: mp3d
  - override /trainer: gpu
  - override /model/optim: paper

task_name: table6_sources
test: true
data:
  batch_size: 1
trainer:
  max_epochs: 100

hydra:
  sweeper:
    params:
      row: table6/b2_imagenet_4_rgb,table6/b2_sunrgbd_4_rgbd,table6/b2_ade20k_4_rgbd,table6/b2_ade20k_4_rgb,table6/b2_ade20k_20_rgb,table6/b3_ade20k_4_rgb,table6/b3_ade20k_20_rgb,table6/b4_ade20k_4_rgb,table6/b4_ade20k_20_rgb

table:
  title: "Table 6: model size, pre-training source, sampling points (frames) and modality"
  match: table_row
  columns:
    - {header: "", field: n}
    - {header: Method, field: method}
    - {header: Pre-train, field: pretrain}
    - {header: "#Points", field: points}
    - {header: Modality, field: modality}
    - {header: mIoU, metric: test/miou}
  rows:
    - {key: b2_imagenet_4_rgb, n: ①, method: B2, pretrain: ImageNet, points: 4, modality: RGB, paper: [37.86]}
    - {key: b2_sunrgbd_4_rgbd, n: ②, method: B2, pretrain: SUN-RGBD, points: 4, modality: RGBD, paper: [40.27]}
    - {key: b2_ade20k_4_rgbd, n: ③, method: B2, pretrain: ADE20K, points: 4, modality: RGBD, paper: [40.15]}
    - {key: b2_ade20k_4_rgb, n: ④, method: B2, pretrain: ADE20K, points: 4, modality: RGB, paper: [37.71]}
    - {key: b2_ade20k_20_rgb, n: ⑤, method: B2, pretrain: ADE20K, points: 20, modality: RGB, paper: [40.02]}
    - {key: b3_ade20k_4_rgb, n: ⑥, method: B3, pretrain: ADE20K, points: 4, modality: RGB, paper: [38.78]}
    - {key: b3_ade20k_20_rgb, n: ⑦, method: B3, pretrain: ADE20K, points: 20, modality: RGB, paper: [39.98]}
    - {key: b4_ade20k_4_rgb, n: ⑧, method: B4, pretrain: ADE20K, points: 4, modality: RGB, paper: [40.44]}
    - {key: b4_ade20k_20_rgb, n: ⑨, method: B4, pretrain: ADE20K, points: 20, modality: RGB, paper: [40.88]}
  note: >-
    The paper's reference row, SMNet (SUN-RGBD, 20 frames, RGB-D): 36.77 mIoU, is Table 1's smnet row.
