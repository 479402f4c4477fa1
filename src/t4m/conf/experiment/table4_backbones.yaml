# @package _global_
# Table 4 of the paper: the backbone zoo in the one-stage Trans4Map framework (BAM memory), and SMNet
# (RedNet RGB-D features + GRU memory), 20 frames a crop, trained then tested on Matterport3D's whole floors:
#   t4m-train -m experiment=table4_backbones        (debug=smoke: every row in minutes on a CPU)
# then  t4m-tables logs/table4_backbones/multiruns/<date>   (t4m-params gives the #Param column alone)
# Also runs with data=synthetic_paper (the embedded world at paper size; tested on its val crops).
defaults:
  - override /data: mp3d
  - override /model/encoder: mit_b2
  - override /model/memory: bam
  - override /trainer: gpu
  - override /model/optim: paper

task_name: table4_backbones
test: true
data:
  frames: 20
  batch_size: 1
trainer:
  max_epochs: 100

# SMNet's row pairs RedNet with SMNet's GRU; every other row uses BAM. (The sweeper takes a product of
# its parameters, so the memory follows the backbone here; gru.yaml and bam.yaml differ only in `name`.)
table4_memory:
  rednet: gru
table4_modality:      # SMNet's RedNet is RGB-D; every Trans4Map row of Table 4 is RGB only
  rednet: rgbd
model:
  modality: ${oc.select:table4_modality.${model.encoder.backbone},rgb}
  memory:
    name: ${oc.select:table4_memory.${model.encoder.backbone},bam}

hydra:
  sweeper:
    params:
      model/encoder: rednet,convnext_t,convnext_s,fan_t,fan_s,swin_t,swin_s,mit_b1,mit_b2,mit_b3,mit_b4

table:
  title: "Table 4: comparison of different backbones (#Param and mIoU on Matterport3D)"
  match: model.encoder.backbone
  columns:
    - {header: Method, field: method}
    - {header: Backbone, field: backbone}
    - {header: "#Param (M)", metric: params_m, percent: false, decimals: 1}
    - {header: "mIoU (%)", metric: test/miou}
  rows:
    - {key: rednet, method: SMNet, backbone: RedNet, paper: [83.9, 36.77]}
    - {key: convnext_tiny, method: ConvNeXt, backbone: ConvNeXt-T, paper: [31.1, 35.91]}
    - {key: convnext_small, method: ConvNeXt, backbone: ConvNeXt-S, paper: [52.7, 36.49]}
    - {key: fan_tiny_12_p16_224, method: FAN, backbone: FAN-T, paper: [9.8, 31.07]}
    - {key: fan_small_12_p16_224, method: FAN, backbone: FAN-S, paper: [31.3, 34.62]}
    - {key: swin_tiny_patch4_window7_224, method: Swin, backbone: Swin-T, paper: [30.8, 34.19]}
    - {key: swin_small_patch4_window7_224, method: Swin, backbone: Swin-S, paper: [52.1, 36.80]}
    - {key: mit_b1, method: Trans4Map, backbone: MiT-B1, paper: [15.4, 34.38]}
    - {key: mit_b2, method: Trans4Map, backbone: MiT-B2, paper: [27.5, 40.02]}
    - {key: mit_b3, method: Trans4Map, backbone: MiT-B3, paper: [47.4, 39.98]}
    - {key: mit_b4, method: Trans4Map, backbone: MiT-B4, paper: [64.1, 40.88]}
  note: >-
    The paper's SMNet row is its two-stage pipeline (Table 1); here RedNet + GRU train end to end in the
    one-stage framework, as every other row. Backbones start from model/pretrain (none by default: add
    model/pretrain=ade20k or imagenet with your weight files for the paper's setting).
