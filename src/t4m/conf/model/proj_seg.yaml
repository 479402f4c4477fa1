# Two-stage Proj. -> Seg. (paper Fig. 2 (a)): every crop's frames projected by the max-height rule into a top-down
# image (the highest point's RGB per cell, and its height above the floor), then a 2D segmentation network (any
# backbone + a per-pixel head) trained on those images with the map loss.
defaults:
  - encoder: mit_b0
  - pretrain: none
  - optim: quickstart
  - projector: maxh    # the max-height rule (the soft projector is for the memory pipelines)
  - _self_

_target_: t4m.training.tasks.ProjSegTask
modality: rgbd        # rgbd: RGB + height (the height map in the depth branch) | rgb: the image alone
num_classes: 13
exclude_labels: []
