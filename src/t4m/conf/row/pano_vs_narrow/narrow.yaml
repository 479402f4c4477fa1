# @package _global_
# pano_vs_narrow row: four narrow pinhole frames per waypoint, the tiny_narrow world (as data=synthetic_narrow;
# set as keys so that `data=synthetic_pano` on the command line, which debug=smoke needs, keeps both rows).
data:
  root: ${paths.data_dir}/synthetic_tiny_narrow
  preset: tiny_narrow
  camera: pinhole
table_row: narrow
