# @package _global_
# rgb_only row: the sensor's depth, the paper's max-height projection (the reference).
defaults:
  - override /model/projector: maxh

table_row: sensor_maxh
