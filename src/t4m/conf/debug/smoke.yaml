# @package _global_
# Smoke runs (as lightning-hydra-template's debug configs): every row of a paper table in minutes on a CPU,
#   t4m-train -m experiment=table1_mp3d debug=smoke      then      t4m-tables logs/table1_mp3d/multiruns/<date>
# The models stay as the experiment builds them; the data become the Matterport3D-like fixture (written on
# first use; data=synthetic_tiny on the command line for the procedural world), 2 frames a crop, 1 training
# step and 1 validation batch, no pre-trained weight files, and two generated floors stand in for Replica's
# test scenes. The numbers check that everything runs, not the paper.
defaults:
  - override /data: mp3d_fixture
  - override /trainer: cpu
  - override /model/pretrain: none
  - override /logger: csv

debug_mode: smoke
data:
  frames: 2
  batch_size: 1
  num_workers: 0
trainer:
  max_epochs: 1
  limit_train_batches: 1
  limit_val_batches: 1
  num_sanity_val_steps: 0
  log_every_n_steps: 1
callbacks:
  model_checkpoint: null   # only last.ckpt (large backbones write hundreds of MB a checkpoint)
  progress_bar: null
paths:
  replica_dir: ${paths.data_dir}/replica_fixture
replica_fixture:       # Replica's stand-in (data/replica.yaml): two generated test floors at the data's preset
  preset: ${oc.select:data.preset,tiny}
  envs: {test: 2}
  tour_frames: 12
  seed: 1
test_chunk_frames: 6
