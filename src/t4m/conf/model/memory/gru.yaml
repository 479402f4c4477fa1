# Table 5, first row "GRU (SMNet)": one forward GRU over the frames (SMNet's memory).
defaults: [_base, _self_]

name: gru
