# Trans4Map: backbone + SegFormer head -> online projection -> memory -> map decoder.
defaults:
  - backbone: mit_b0
  - memory: bam
  - _self_

_target_: t4m.training.module.MapSegmentationTask
num_classes: 13
exclude_labels: []
projector:
  _target_: t4m.geometry.MapProjector
  map_size: ${data.map_size}
  resolution: ${data.resolution}
  ceiling_margin: 0.5
optimizer:            # AdamW lr 6e-5, betas (0.9, 0.999), weight decay 1e-3 (published recipe)
  _target_: torch.optim.AdamW
  _partial_: true
  lr: 6.0e-5
  betas: [0.9, 0.999]
  weight_decay: 1.0e-3
scheduler:            # LambdaLR factor 0.8 ** (epoch // 30)
  _target_: t4m.training.schedules.step_decay
  _partial_: true
  gamma: 0.8
  step_epochs: 30
