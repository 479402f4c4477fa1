# @package model
# The published recipe: AdamW lr 6e-5, betas (0.9, 0.999), weight decay 1e-3; LambdaLR 0.8 ** (epoch // 30);
# the plain cross-entropy on the observed cells.
class_balance: 0.0
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: 6.0e-5
  betas: [0.9, 0.999]
  weight_decay: 1.0e-3
  fused: true          # the same AdamW, one kernel for all parameters (not ~10 passes per tensor)
scheduler:
  _target_: t4m.training.schedules.step_decay
  _partial_: true
  gamma: 0.8
  step_epochs: 30
scheduler_interval: epoch
