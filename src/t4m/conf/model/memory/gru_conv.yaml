# Table 5 row 1 "GRU + Conv": forward GRU, then a 1x1 conv H -> H.
defaults: [_base, _self_]

name: gru_conv
