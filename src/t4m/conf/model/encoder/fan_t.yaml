# FAN-T (ViT) + SegFormer all-MLP head (64 wide, as published) -> 64 channels at 1/4.
_target_: t4m.models.encoder.build_encoder
backbone: fan_tiny_12_p16_224
pretrained: null      # a local weight file (timm / official format); nothing is downloaded
pretrained_strict: true   # false: load what fits and log the skipped keys
head_dim: 64
out_channels: 64
drop_path_rate: 0.1
modality: ${model.modality}  # set model.modality=rgbd for the dual-modal encoder (paper Sec. 3.2)
