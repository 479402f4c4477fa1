# Where data, logs and run outputs go; T4M_DATA_DIR / T4M_LOG_DIR override the defaults.
root_dir: ${oc.env:PWD,.}
data_dir: ${oc.env:T4M_DATA_DIR,${paths.root_dir}/data}
log_dir: ${oc.env:T4M_LOG_DIR,${paths.root_dir}/logs}
output_dir: ${hydra:runtime.output_dir}
