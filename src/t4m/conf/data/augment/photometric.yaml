# Photometric training augmentation on the device (kornia; training batches only, never val/test; depth,
# poses and maps untouched). Shared by every training data config (their defaults: `augment: photometric`).
# Off: the published recipe trains without it. data.augment.enabled=true turns it on; an operation set to
# null is left out (data.augment.blur=null).
enabled: false
same_on_sequence: true  # one colour / blur draw per crop, shared by its frames
color_jitter: {p: 0.8, brightness: 0.25, contrast: 0.25, saturation: 0.25, hue: 0.02}
blur: {p: 0.2, kernel_size: 5, sigma: [0.1, 1.2]}
noise: {p: 0.2, std: 0.02}
