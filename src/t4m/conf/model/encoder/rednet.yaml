# SMNet's RGB-D RedNet (two ResNet-50s fused by addition + transposed-conv decoder with skip "agant" layers):
# 64-channel last-layer features at 1/2 resolution, no SegFormer head. Pair with model/memory=gru for SMNet.
_target_: t4m.models.encoder.build_encoder
backbone: rednet
pretrained: null      # a local RedNet weight file; nothing is downloaded
pretrained_strict: true   # false: load what fits and log the skipped keys
out_channels: 64
drop_path_rate: 0.0
modality: ${model.modality}  # RedNet always takes depth: use it with model.modality=rgbd
