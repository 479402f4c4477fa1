# Where data, logs, run outputs, caches and weight files go; T4M_DATA_DIR / T4M_LOG_DIR / T4M_CACHE_DIR /
# T4M_WEIGHTS_DIR override the defaults.
root_dir: ${oc.env:PWD,.}
data_dir: ${oc.env:T4M_DATA_DIR,${paths.root_dir}/data}
log_dir: ${oc.env:T4M_LOG_DIR,${paths.root_dir}/logs}
output_dir: ${hydra:runtime.output_dir}
cache_dir: ${oc.env:T4M_CACHE_DIR,${paths.data_dir}/cache}        # two-stage features (model=smnet)
weights_dir: ${oc.env:T4M_WEIGHTS_DIR,${paths.root_dir}/weights}  # pre-trained weight files (model/pretrain)
replica_dir: ${paths.data_dir}/replica                             # Replica test scenes (data=replica)
