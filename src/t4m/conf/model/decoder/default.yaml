# The published map decoder (t4m.models.decoder.MapDecoder): conv 7x7 -> 128, 3x3 -> 64, 3x3 -> 48, 3x3 -> 48,
# 1x1 -> num_classes. A factory: the task builds it with the memory's output channels as in_channels.
_target_: t4m.models.decoder.MapDecoder
_partial_: true
num_classes: ${model.num_classes}
conv_algorithm: auto   # auto: the 7x7 convolution by FFT in float32 on CPU maps of 10 000+ cells, else direct | fft
