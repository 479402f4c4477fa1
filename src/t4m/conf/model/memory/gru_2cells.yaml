# Table 5 row 2 "GRU + 2 GRUCells": two stacked GRU cells per step, forward only.
defaults: [_base, _self_]

name: gru_2cells
