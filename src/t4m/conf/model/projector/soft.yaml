# The differentiable projection (t4m.geometry.SoftProjector): each pixel is splatted into the cells around
# its continuous cell coordinate, and a soft z-buffer favours a cell's highest pixels; the map loss reaches
# depth, pose and intrinsics. For the memory pipelines (model=trans4map, smnet).
defaults:
  - maxh
  - _self_

_target_: t4m.geometry.SoftProjector
tau: 0.01             # z-buffer temperature, metres (0: the hard z-buffer)
weights: bilinear     # bilinear: the 4 cells around the point | nearest: the cell of the cell rule
threshold: 0.05       # weight mass above which a frame observes a cell
pixels: features      # features: the pixels on the features' grid | image: every pixel (features upsampled)
