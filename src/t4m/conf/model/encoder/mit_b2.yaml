# MiT-B2 (SegFormer's Mix Transformer) + SegFormer all-MLP head (256 wide) -> 64 channels at 1/4.
_target_: t4m.models.encoder.build_encoder
backbone: mit_b2
pretrained: null      # a local weight file, e.g. mit_b2.pth; nothing is downloaded
pretrained_strict: true   # false: load what fits and log the skipped keys
head_dim: 256
out_channels: 64
drop_path_rate: 0.1
modality: ${model.modality}  # set model.modality=rgbd for the dual-modal encoder (paper Sec. 3.2)
