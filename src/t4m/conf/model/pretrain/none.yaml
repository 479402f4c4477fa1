# @package model.backbone
# No pre-training: the backbone starts from random weights (or from model.backbone.pretrained=PATH).
pretrained: null
