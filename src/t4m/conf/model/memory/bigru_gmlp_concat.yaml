# Table 5 row 4 "BiGRU + gMLP + Concatenate": BiGRU, gMLP block (7x7 local gating), 2H channels out.
defaults: [_base, _self_]

name: bigru_gmlp_concat
