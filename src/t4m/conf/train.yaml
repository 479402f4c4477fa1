# t4m-train: train a mapper end to end. Default: MiT-B0 + BAM on the embedded tiny world, on the CPU.
defaults:
  - _self_
  - data: synthetic_tiny
  - model: trans4map
  - trainer: cpu
  - logger: default
  - callbacks: default
  - paths: default
  - hydra: default
  - experiment: null
  - row: null          # one row of a paper table (conf/row/<table>/<row>.yaml); the table experiments sweep it
  - debug: null        # debug=smoke: every row of a table in minutes on a CPU

task_name: train
seed: 9876           # the published recipe's seed
keep_freed_memory: true   # freed host memory stays with the process for the next step (no page faults; glibc)
ckpt_path: null      # resume: a .ckpt file, a run folder, or `last` (this run's, else the newest, last.ckpt)
test: false          # also test after fitting (whole floors where the test data has them): metrics test/...
test_data: null      # the test's data config (null: data), e.g. Replica for Table 2
test_chunk_frames: 20   # whole-floor test: frames encoded at a time
table_row: null      # the paper-table row this run is (set by conf/row/*); t4m-tables places runs by it
weights_from: null   # a finished multirun of the same table rows: test that row's checkpoint instead of training

hydra:
  help:
    app_name: t4m-train
    header: |-
      t4m-train: train a mapper end to end, then (test=true) test it; the run folder gets checkpoints/,
      maps/latest.png (prediction | ground truth | observed of a val crop) and metrics.json.
      Default: MiT-B0 + BAM on the embedded tiny world, on the CPU.
      Usage: t4m-train [group=option ...] [key=value ...]   (-m: a sweep over comma-separated values)
      Resume: ckpt_path=RUN/checkpoints/last.ckpt; evaluate: t4m-eval ckpt_path=RUN/checkpoints/last.ckpt
    footer: |-
      Hydra's own options: t4m-train --hydra-help
    template: |-
      ${hydra.help.header}

      == Config groups (group=option) ==
      ${t4m_groups:data,model,model/encoder,model/memory,model/decoder,model/projector,model/optim,model/pretrain,trainer,logger,callbacks,experiment,debug,hydra/launcher}

      == Config (override any key: key=value) ==
      $CONFIG
      ${hydra.help.footer}
