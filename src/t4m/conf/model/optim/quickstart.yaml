# @package model
# A short from-scratch run (the laptop default, a few hundred steps): the published optimiser with a
# larger learning rate, warmed up and cosine-annealed per step over the whole run. The published lr
# (6e-5) assumes an ImageNet/ADE20K-pretrained backbone and 100 epochs. The map loss is the published
# plain cross-entropy; model.class_balance=0.5 weighs labels by their inverse square-root frequency, which
# favours rare classes (mIoU) over the overall cell accuracy (Acc).
class_balance: 0.0
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: 1.0e-3
  betas: [0.9, 0.999]
  weight_decay: 1.0e-3
  fused: true          # the same AdamW, one kernel for all parameters (not ~10 passes per tensor)
scheduler:
  _target_: t4m.training.schedules.warmup_cosine
  _partial_: true
  warmup_steps: 20
scheduler_interval: step
