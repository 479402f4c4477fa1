# Table 5 row 5 "BiGRU + gMLP + Conv Fusion": BiGRU, gMLP block, 1x1 conv 2H -> H.
defaults: [_base, _self_]

name: bigru_gmlp_conv
