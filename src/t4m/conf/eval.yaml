# t4m-eval ckpt_path=PATH: evaluate a checkpoint on a split and print the metric table.
defaults:
  - _self_
  - data: synthetic_tiny
  - trainer: cpu
  - paths: default
  - hydra: default

task_name: eval
seed: 9876
keep_freed_memory: true   # freed host memory stays with the process for the next step (no page faults; glibc)
ckpt_path: ???
split: val
# Take the data config stored in the checkpoint (true) or the one composed here (false).
data_from_checkpoint: false
exclude_labels: null   # e.g. [5] for Replica (fireplace)
# auto: whole-floor evaluation for split=test of a data module with whole-floor tours (data=mp3d,
# data=replica): each scene's tour streamed onto its floor map, predictions in ${paths.output_dir}/semmap/;
# crops otherwise. true / false force one mode.
whole_floor: auto
chunk_frames: 20      # whole floor: frames encoded at a time (bounds memory; the result does not depend on it)
device: auto          # whole floor: auto (cuda if available) | cpu | cuda | cuda:1 (crops use trainer=...)

hydra:
  help:
    app_name: t4m-eval
    header: |-
      t4m-eval: evaluate a t4m checkpoint (t4m-train's, or t4m-convert's) on a data split and print the
      metric table; writes metrics.json, metrics.md and metrics.csv into the run folder, and for whole
      floors (split=test of data=mp3d / data=replica) semmap/{env}.h5 and semmap/{env}.png.
      The model is the checkpoint's; the data must have its map size and resolution.
      Usage: t4m-eval ckpt_path=RUN/checkpoints/last.ckpt [data=...] [split=val|test] [key=value ...]
    footer: |-
      Hydra's own options: t4m-eval --hydra-help
    template: |-
      ${hydra.help.header}

      == Config groups (group=option) ==
      ${t4m_groups:data,trainer}

      == Config (override any key: key=value) ==
      $CONFIG
      ${hydra.help.footer}
