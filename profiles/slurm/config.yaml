# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm):
#   pip install -c constraints.txt snakemake-executor-plugin-slurm==2.8.0
#   snakemake --profile profiles/slurm --configfile config/paper.yaml all
# Every rule's threads, mem_mb and runtime come from the rules (and so from the config:
# training.mem_mb / runtime / gpus, eval.mem_mb, rl.mem_mb / runtime, ...); set your account
# and partitions here.  Run under SLURM on a one-node test cluster only (SLURM 22.05, no
# real GPU, the smoke config's jobs for one model's training and evaluation):
# tests/test_slurm.py, docs/reproducibility.md.  Check it on your cluster first; without
# an accounting database (sacct) add `slurm-status-command: squeue`.
executor: slurm
jobs: 200
latency-wait: 60
rerun-incomplete: true
default-resources:
  slurm_account: "CHANGE_ME"      # your SLURM account
  slurm_partition: "cpu"          # the CPU partition
  mem_mb: 4000
  runtime: 60                     # minutes
set-resources:
  # The training jobs run on a GPU node (training.device / rl.device: auto picks CUDA):
  # the main grid, the mech diagnosis models, the layout study's models, the RL arms.
  train:
    slurm_partition: "gpu"
    gres: "gpu:1"
  mech_train:
    slurm_partition: "gpu"
    gres: "gpu:1"
  layout_train:
    slurm_partition: "gpu"
    gres: "gpu:1"
  rl_train:
    slurm_partition: "gpu"
    gres: "gpu:1"
  evaluate:
    runtime: 240
