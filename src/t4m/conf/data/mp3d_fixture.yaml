# A tiny synthetic Matterport3D stand-in in SMNet's published layout, written on first use
# (t4m.world.mp3d_like; also `t4m-data synth-mp3d ROOT`): one train, one val and one test scene,
# 8-frame crops of 96x128 frames on 100x100 cells of 5 cm, a 12-frame tour per scene.
# Everything else (augmentation, frames, exclude_labels) as data/mp3d.
defaults:
  - mp3d
  - _self_

_target_: t4m.data.mp3d.Matterport3DFixtureDataModule
root: ${paths.data_dir}/mp3d_fixture
preset: tiny
seed: 0
envs: {train: 1, val: 1, test: 1}
crops_per_env: 2
tour_frames: 12
crop_frames: 8
batch_size: 2
num_workers: 0
map_size: [100, 100]
resolution: 0.05
