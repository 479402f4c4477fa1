# Any timm model with features_only support (its stride 4/8/16/32 levels) + SegFormer all-MLP head -> 64 ch at 1/4.
# Pick the model with the `name` field:  model/backbone=timm model.backbone.name=resnet50
# (`name` is build_encoder's alias of `backbone`, the field of the named backbone configs).
_target_: t4m.models.encoder.build_encoder
name: resnet50
pretrained: null      # a local weight file in timm's format; nothing is downloaded
pretrained_strict: true   # false: load what fits and log the skipped keys
head_dim: 256
out_channels: 64
drop_path_rate: 0.0
modality: ${model.modality}  # set model.modality=rgbd for the dual-modal encoder (paper Sec. 3.2)
