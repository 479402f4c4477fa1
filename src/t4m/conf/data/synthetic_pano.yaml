# The embedded world seen by 360-degree panoramas: one 64x128 equirectangular frame per waypoint of a 4-waypoint
# walk (depth: the range along each pixel's ray), into synthetic_tiny's 100x100 cells of 5 cm. The projector
# follows data.camera.
defaults:
  - synthetic_tiny
  - _self_

root: ${paths.data_dir}/synthetic_tiny_pano
preset: tiny_pano
camera: equirect
