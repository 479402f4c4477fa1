# The map decoder with every convolution nn.Conv2d's direct one, as the published code (bench_train_step.py's
# and bench_decoder.py's "published" decoder).
defaults: [default, _self_]

conv_algorithm: direct
