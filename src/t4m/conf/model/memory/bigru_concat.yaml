# Table 5 row 3 "BiGRU + Concatenate": forward + backward GRU, 2H channels to the decoder.
defaults: [_base, _self_]

name: bigru_concat
