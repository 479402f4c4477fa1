# Replica: test-only whole floors (tours/, semmap/, observed_masks/, semmap_GT_info.json under data.root),
# evaluated with a checkpoint trained on Matterport3D: t4m-eval data=replica split=test ckpt_path=...
# Fireplace (label 5) is left out of every mean. Asking for train or val raises.
_target_: t4m.data.mp3d.ReplicaDataModule
root: ${paths.replica_dir}
frames: null
projection: online
batch_size: 1
num_workers: 0
map_size: [250, 250]      # the model's crop size; whole floors take their size from semmap_GT_info.json
resolution: 0.02
exclude_labels: [5]
exclude_envs: [room_2]    # left out of the published Replica evaluation
# A generated stand-in written at root on first use (t4m.world.mp3d_like arguments), null for the real scenes;
# debug=smoke sets the top-level replica_fixture, so that Table 2's smoke runs need no Replica data.
fixture: ${oc.select:replica_fixture,null}
