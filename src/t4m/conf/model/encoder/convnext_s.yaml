# ConvNeXt-S + SegFormer all-MLP head (768 wide, as published) -> 64 channels at 1/4.
defaults: [_base, _self_]

backbone: convnext_small
head_dim: 768
