# @package model.encoder
# SUN-RGBD pre-training (paper Table 6, SMNet's RedNet): RGB-D weights with separate RGB and depth branches, as
# ${paths.weights_dir}/sunrgbd/<backbone>.pth: RedNet's checkpoint, or for the dual-modal MiT an RGB-D encoder's
# state (RGB branch under `backbone.*`, depth branch under `depth_backbone.*`, t4m's layout; a 3-channel depth
# stem is averaged). A file without a depth branch initialises it from the RGB weights.
pretrained: ${paths.weights_dir}/sunrgbd/${model.encoder.backbone}.pth
