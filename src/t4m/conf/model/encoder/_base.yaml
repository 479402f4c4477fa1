# What every model/encoder option shares (each extends it: `defaults: [_base, _self_]`, then its backbone and
# what differs): a backbone + SegFormer all-MLP head -> 64 channels at 1/4 (t4m.models.encoder.build_encoder).
# Selected alone it is MiT-B0.
_target_: t4m.models.encoder.build_encoder
backbone: mit_b0      # t4m's mit_b0 .. mit_b5, fan_*, rednet, or any timm model with features_only support
pretrained: null      # a local weight file (timm / official format), e.g. mit_b2.pth; nothing is downloaded
pretrained_strict: true   # false: load what fits and log the skipped keys
head_dim: 256         # the head's per-level width
out_channels: 64
drop_path_rate: 0.1
modality: ${model.modality}  # set model.modality=rgbd for the dual-modal encoder (paper Sec. 3.2)
torch_compile: false  # true: the encoder's forward compiled by torch.compile (see conf/trainer/gpu.yaml)
wrap: false           # true: 360-degree panoramas; convolutions pad the width circularly (not for rednet)
