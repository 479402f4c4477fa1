# SMNet's RGB-D RedNet (two ResNet-50s fused by addition + transposed-conv decoder with skip "agant" layers):
# 64-channel last-layer features at 1/2 resolution, no SegFormer head (head_dim unused). It always takes
# depth: use it with model.modality=rgbd; pair with model/memory=gru for SMNet.
defaults: [_base, _self_]

backbone: rednet
drop_path_rate: 0.0
