# Swin-T + SegFormer all-MLP head (768 wide, as published) -> 64 channels at 1/4.
_target_: t4m.models.encoder.build_encoder
backbone: swin_tiny_patch4_window7_224
pretrained: null      # a local weight file (timm / official format); nothing is downloaded
pretrained_strict: true   # false: load what fits and log the skipped keys
head_dim: 768
out_channels: 64
drop_path_rate: 0.2
modality: ${model.modality}  # set model.modality=rgbd for the dual-modal encoder (paper Sec. 3.2)
