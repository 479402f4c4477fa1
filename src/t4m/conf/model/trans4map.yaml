# Trans4Map (one-stage, paper Fig. 2 (d)): backbone + SegFormer head -> online projection -> memory -> map decoder.
# One of the model group's pipelines (model=trans4map|smnet|seg_proj|proj_seg|seg_gt_proj), which all keep the
# same part slots (encoder, pretrain, optim) so that a table-wide override composes for every row.
defaults:
  - encoder: mit_b0
  - pretrain: none   # imagenet | ade20k | sunrgbd: local weight files under paths.weights_dir (Table 6)
  - memory: bam
  - decoder: default   # direct: nn.Conv2d's convolutions, as the published code
  - projector: maxh    # the paper's max-height winners | soft: the differentiable splat
  # quickstart: the from-scratch laptop default; paper: the published recipe, which every paper
  # experiment (conf/experiment/table*.yaml) selects with `override /model/optim: paper`.
  - optim: quickstart
  - _self_

_target_: t4m.training.tasks.Trans4MapTask
# rgb: RGB frames only (default); rgbd: a depth branch of the same backbone, added after every stage.
modality: rgb
num_classes: 13
exclude_labels: []
# sensor: map with the given depth | predicted: map from RGB alone, with the depth the depth head predicts from
# the encoder's features (the given depth then only supervises it, where it is > 0)
depth: sensor
depth_head:
  _target_: t4m.models.depth.build_depth_head
  _partial_: true      # built by the task, on the encoder's channels, with model.depth=predicted only
  name: conv           # a registered depth head (t4m.models.depth): conv | linear
depth_loss: 1.0        # weight of the depth head's L1 loss (metres) beside the map loss; 0: the map loss alone
