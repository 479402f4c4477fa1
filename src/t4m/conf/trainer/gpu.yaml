# One CUDA GPU, and the GPU policy every GPU trainer shares (trainer=ddp extends it).
# precision: bf16-mixed runs the encoder, the memory's matrix products and the decoder in bfloat16 under
#   autocast (the memory's map states, gates and state updates stay float32; the projection's geometry runs
#   in float32 outside autocast). On GPUs without native bf16 (before Ampere) the training process says so
#   once and trains in float32; trainer.precision=16-mixed gives float16 autocast with loss scaling there.
#   bf16-true / 16-true are refused when the trainer is built (use bf16-mixed / 16-mixed).
# float32_matmul_precision: high lets the float32 matrix products (32-true runs, and what autocast leaves in
#   float32) use TF32 tensor cores; cuDNN convolutions use TF32 by PyTorch's default. highest: IEEE float32.
# benchmark: cuDNN picks the fastest convolution algorithms for the fixed crop and map sizes.
# deterministic: true becomes "warn" on CUDA (t4m-train says so): some kernels the model uses (the bilinear
#   upsampling's backward in the SegFormer head) have no deterministic CUDA version, and "warn" keeps every
#   other operation deterministic. Runs on the CPU take true as it is.
# Data loading (trainer/loader/gpu.yaml, merged into data): worker processes prepare the next batches while
#   the GPU trains; batches are copied from pinned memory (the data module pins them on CUDA).
# channels-last: the memory hands the map decoder (B, Hm, Wm, C) memory, so the decoder's convolutions
#   (most of the model's convolution work) already run channels-last (NHWC, the tensor-core layout); the
#   encoder's are MiT's patch embeddings and depthwise 3x3 convolutions between transformer blocks, which
#   work on token sequences, and stay as they are.
# torch.compile is off: the memory's recurrence is a Python loop over the frames with data-dependent row
#   counts (graph breaks at every step), so only the encoder compiles: model.encoder.torch_compile=true
#   (first step: minutes). Leave it off unless `bench_train_step.py --compile` on your GPU shows a gain.
defaults:
  - default
  - loader@_global_.data: gpu
  - _self_
accelerator: gpu
devices: ${oc.decode:${oc.env:SLURM_NTASKS_PER_NODE,1}}   # under SLURM: one GPU per task, else 1
precision: bf16-mixed
float32_matmul_precision: high
benchmark: true
