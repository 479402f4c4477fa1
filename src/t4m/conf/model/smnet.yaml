# Two-stage SMNet (paper Fig. 2 (c), Table 3's two-stage row): a frozen egocentric encoder (RedNet, RGB-D, as
# SMNet; any model/encoder) encodes every frame once and its features are stored under feature_cache (keyed by
# the encoder weights' digest and the frame file's content, so later runs reuse them); the memory (SMNet: one
# GRU) and the map decoder then train on the stored features. The encoder's weights: model/pretrain (a weight
# file, e.g. sunrgbd for RedNet) or encoder_from (a finished seg_proj / trans4map run's checkpoint, whose
# backbone and modality model/encoder and model.modality must match).
defaults:
  - encoder: rednet
  - pretrain: none
  - memory: gru
  - decoder: default
  - projector: maxh
  - optim: quickstart
  - _self_

_target_: t4m.training.tasks.SMNetTask
modality: rgbd
feature_cache: ${paths.cache_dir}/features
feature_dtype: float32   # float16 halves the storage
encoder_from: null
chunk_frames: 8          # frames encoded at a time while storing
num_classes: 13
exclude_labels: []
