# The embedded world seen as synthetic_pano's walks are, by four narrow pinhole frames per waypoint (32x64,
# 90 degrees wide, turned by 90 degrees: the panorama's pixels), into synthetic_tiny's 100x100 cells of 5 cm.
defaults:
  - synthetic_tiny
  - _self_

root: ${paths.data_dir}/synthetic_tiny_narrow
preset: tiny_narrow
