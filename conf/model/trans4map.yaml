# Trans4Map: backbone + SegFormer head -> online projection -> memory -> map decoder.
defaults:
  - backbone: mit_b0
  - memory: bam
  # quickstart: the from-scratch laptop default; paper: the published recipe, which every paper
  # experiment (conf/experiment/table*.yaml) selects with `override /model/optim: paper`.
  - optim: quickstart
  - _self_

_target_: t4m.training.module.MapSegmentationTask
# rgb: RGB frames only (default); rgbd: a depth branch of the same backbone, added after every stage.
modality: rgb
num_classes: 13
exclude_labels: []
projector:
  _target_: t4m.geometry.MapProjector
  map_size: ${data.map_size}
  resolution: ${data.resolution}
  ceiling_margin: 0.5
