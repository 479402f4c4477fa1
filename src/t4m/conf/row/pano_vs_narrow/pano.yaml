# @package _global_
# pano_vs_narrow row: one equirectangular panorama per waypoint (data=synthetic_pano, the experiment's data),
# the encoder's convolutions wrapping around the panorama's width.
model:
  encoder:
    wrap: true
table_row: pano
