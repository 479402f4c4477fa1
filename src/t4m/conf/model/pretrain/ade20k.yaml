# @package model.encoder
# ADE20K pre-training (paper Tables 1, 4-6): SegFormer's ADE20K checkpoints (`state_dict` with `backbone.*` beside
# `decode_head.*`, e.g. segformer.b2.512x512.ade.160k.pth) as ${paths.weights_dir}/ade20k/<backbone>.pth. Only the
# backbone is taken; RGB-D models share it with the depth branch (stem averaged), as the paper's ADE20K RGB-D row.
pretrained: ${paths.weights_dir}/ade20k/${model.encoder.backbone}.pth
