# One CUDA GPU.
# precision: bf16-mixed runs the encoder, the memory's matrix products and the decoder in bfloat16 under
#   autocast (the memory's map states, gates and state updates stay float32). On GPUs without native bf16
#   (before Ampere) t4m-train says so once and trains in float32 instead; trainer.precision=16-mixed gives
#   float16 autocast with loss scaling there.
# channels-last: the memory hands the map decoder (B, Hm, Wm, C) memory, so the decoder's convolutions
#   (most of the model's convolution work) already run channels-last (NHWC, the tensor-core layout); the
#   encoder's are MiT's patch embeddings and depthwise 3x3 convolutions between transformer blocks, which
#   work on token sequences, and stay as they are.
# benchmark: cuDNN picks the fastest convolution algorithms for the fixed crop and map sizes.
# torch.compile is off: the memory's recurrence is a Python loop over the frames with data-dependent row
#   counts (graph breaks at every step), so only the encoder compiles: +model.backbone.torch_compile=true
#   (first step: minutes). Its effect has not been measured on a GPU (none was available to the project);
#   on a 2-core CPU it made the MiT-B2 step 8 % slower and its first step took 137 s (README, "Benchmarks").
#   Leave it off unless `bench_train_step.py --compile` on your GPU shows a gain.
defaults:
  - default
accelerator: gpu
devices: ${oc.decode:${oc.env:SLURM_NTASKS_PER_NODE,1}}   # under SLURM: one GPU per task, else 1
precision: bf16-mixed
benchmark: true
