# Laptop default: the CPU, sized so the tiny world trains in minutes.
defaults:
  - default
accelerator: cpu
devices: 1
max_epochs: 6
# No time cap: a cap would stop slower machines before the schedule ends (a different result, with the
# learning rate not annealed); trainer.max_time="00:00:15:00" sets one.
max_time: null
