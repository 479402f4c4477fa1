# Laptop default: the CPU, sized so the tiny world trains in minutes.
defaults:
  - default
accelerator: cpu
devices: 1
max_epochs: 6
max_time: "00:00:13:30"
