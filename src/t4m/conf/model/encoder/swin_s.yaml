# Swin-S + SegFormer all-MLP head (768 wide, as published) -> 64 channels at 1/4.
defaults: [_base, _self_]

backbone: swin_small_patch4_window7_224
head_dim: 768
drop_path_rate: 0.3
