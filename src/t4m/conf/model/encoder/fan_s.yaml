# FAN-S (ViT) + SegFormer all-MLP head (64 wide, as published) -> 64 channels at 1/4.
defaults: [_base, _self_]

backbone: fan_small_12_p16_224
head_dim: 64
