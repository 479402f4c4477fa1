# MiT-B0 (SegFormer's Mix Transformer) + SegFormer all-MLP head (256 wide) -> 64 channels at 1/4.
defaults: [_base, _self_]

backbone: mit_b0
