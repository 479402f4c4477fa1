# @package _global_
# rgb_only row: the sensor's depth, the differentiable soft projection.
defaults:
  - override /model/projector: soft

table_row: sensor_soft
