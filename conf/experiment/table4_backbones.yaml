# @package _global_
# Table 4 of the paper: the backbone zoo in the one-stage Trans4Map framework (BAM memory), and SMNet
# (RedNet RGB-D features + GRU memory), on the embedded world at paper size, on one GPU:
#   t4m-train -m experiment=table4_backbones
# then  t4m-tables logs/table4_backbones/multiruns/<date>   (t4m-params gives the #Param column alone)
defaults:
  - override /data: synthetic_paper
  - override /model/backbone: mit_b2
  - override /model/memory: bam
  - override /trainer: gpu
  - override /model/optim: paper

task_name: table4_backbones
data:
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
  modality: ${oc.select:table4_modality.${model.backbone.backbone},rgb}
  memory:
    name: ${oc.select:table4_memory.${model.backbone.backbone},bam}

hydra:
  sweeper:
    params:
      model/backbone: rednet,convnext_t,convnext_s,fan_t,fan_s,swin_t,swin_s,mit_b1,mit_b2,mit_b3,mit_b4

table:
  title: "Table 4: comparison of different backbones (#Param and mIoU on the map)"
  columns:
    - header: Method
      config: model.backbone.backbone
      labels:
        rednet: SMNet
        convnext_tiny: ConvNeXt
        convnext_small: ConvNeXt
        fan_tiny_12_p16_224: FAN
        fan_small_12_p16_224: FAN
        swin_tiny_patch4_window7_224: Swin
        swin_small_patch4_window7_224: Swin
        mit_b1: Trans4Map
        mit_b2: Trans4Map
        mit_b3: Trans4Map
        mit_b4: Trans4Map
    - header: Backbone
      config: model.backbone.backbone
      labels:
        rednet: RedNet
        convnext_tiny: ConvNeXt-T
        convnext_small: ConvNeXt-S
        fan_tiny_12_p16_224: FAN-T
        fan_small_12_p16_224: FAN-S
        swin_tiny_patch4_window7_224: Swin-T
        swin_small_patch4_window7_224: Swin-S
        mit_b1: MiT-B1
        mit_b2: MiT-B2
        mit_b3: MiT-B3
        mit_b4: MiT-B4
    - {header: "#Param (M)", metric: params_m, percent: false}
    - {header: "mIoU (%)", metric: miou}
