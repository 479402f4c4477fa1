# FAN-T (ViT) + SegFormer all-MLP head (64 wide, as published) -> 64 channels at 1/4.
defaults: [_base, _self_]

backbone: fan_tiny_12_p16_224
head_dim: 64
