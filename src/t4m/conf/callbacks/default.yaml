# Checkpoints (best val mIoU, and the latest epoch as last.ckpt), map snapshots after each validation,
# progress bar, LR monitor. (Lightning's save_last only rewrites last.ckpt when a new best is saved,
# so the latest epoch has a checkpoint callback of its own.)
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  monitor: val/miou
  mode: max
  auto_insert_metric_name: false
last_checkpoint:        # checkpoints/last.ckpt after every epoch: what ckpt_path=last resumes
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  save_top_k: 1
  every_n_epochs: 1
  enable_version_counter: false
map_snapshot:
  _target_: t4m.training.callbacks.MapSnapshot
  dirpath: ${paths.output_dir}/maps
  sample_index: 0
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
