# Matterport3D in SMNet's / Trans4Map's published layout (SMNet's data release under data.root):
# smnet_training_data/, smnet_training_data_semmap.h5/.json, info_training_data_crops.json,
# smnet_training_data_maxHIndices_{train,val}/, and for the whole-floor test split tours/, semmap/,
# observed_masks/ (envs_splits.json / semmap_GT_info.json: the root's, else the package copies).
# Frames are 480x640 (SMNet's intrinsics preset); crops 250x250 cells of 2 cm. Check with `t4m-data check`.
defaults:
  - augment: photometric   # data.augment: off unless data.augment.enabled=true (data/augment/)
  - _self_

_target_: t4m.data.mp3d.Matterport3DDataModule
root: ${paths.data_dir}/mp3d
frames: 4                 # leading frames per crop: 4 (the published default) or 20 (all of them)
projection: precomputed   # precomputed: SMNet's maxH files | online: project each depth map on the fly
batch_size: 4
num_workers: 4
map_size: [250, 250]
resolution: 0.02
exclude_labels: []        # every label counts in the Matterport3D means
skip_bad: false           # true: leave out (and count) crops whose files fail `t4m-data check`
