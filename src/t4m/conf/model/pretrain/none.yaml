# @package model.encoder
# No pre-training: the backbone starts from random weights (or from model.encoder.pretrained=PATH).
pretrained: null
