# @package model.encoder
# ImageNet pre-training (paper Table 6): the backbone's classification weights as a local file, e.g. the official
# MiT files mit_b2.pth, timm / official Swin and ConvNeXt checkpoints (classifier dropped). RGB-D models
# initialise their depth branch from them (stem averaged). Put them at ${paths.weights_dir}/imagenet/<backbone>.pth
# (T4M_WEIGHTS_DIR, default ./weights); nothing is downloaded.
pretrained: ${paths.weights_dir}/imagenet/${model.encoder.backbone}.pth
