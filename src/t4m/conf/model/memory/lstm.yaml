# SMNet/Trans4Map mem_update: lstm (not a Table 5 row): one forward LSTM cell, memory = h.
defaults: [_base, _self_]

name: lstm
