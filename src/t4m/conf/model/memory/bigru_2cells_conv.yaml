# Table 5 row 6 "BiGRU + 2 GRUCells + Conv Fusion": two stacked cells per direction, 1x1 conv 2H -> H.
defaults: [_base, _self_]

name: bigru_2cells_conv
