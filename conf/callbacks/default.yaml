# Checkpoints (best val mIoU and last), map snapshots after each validation, progress bar, LR monitor.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  monitor: val/miou
  mode: max
  save_last: true
  auto_insert_metric_name: false
map_snapshot:
  _target_: t4m.training.callbacks.MapSnapshot
  dirpath: ${paths.output_dir}/maps
  sample_index: 0
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
