# Any timm model with features_only support (its stride 4/8/16/32 levels) + SegFormer all-MLP head -> 64
# channels at 1/4.
# Pick the model by name:  model/encoder=timm model.encoder.backbone=resnet50
defaults: [_base, _self_]

backbone: resnet50
drop_path_rate: 0.0
