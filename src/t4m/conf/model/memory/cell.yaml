# Any cell class built as cell_class(input_size, hidden_size) and called as cell(x, h) -> h, run with autograd
# (no hand-written kernel): torch.nn.RNNCell, torch.nn.GRUCell, or a class of your own that Python can import.
defaults: [_base, _self_]

name: cell
cell_class: torch.nn.GRUCell
bidirectional: false    # true: a second cell over the frames in reverse, fused with BAM's 1x1 conv
