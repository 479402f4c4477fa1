# Table 5 row 7 "BiGRU + Conv Fusion (our BAM)": forward + backward GRU (own weights), 1x1 conv 2H -> H.
defaults: [_base, _self_]

name: bam
