#!/bin/bash
# A CubeSat campaign of 10,000 trials as a Slurm job array: 50 tasks, each one shard, each
# shard resumable (a preempted task rerun skips the trials it recorded). Merge when all ended:
#   host-sim campaign merge --out results/big results/big-shard-*
#SBATCH --job-name=vf-campaign
#SBATCH --array=0-49
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --requeue
set -euo pipefail
# Built once beforehand: cargo build --profile vmtest -p firmware-linux -p host-sim --bins
B=${B:-$PWD/target/vmtest}
"$B/host-sim" campaign \
  --seeds 10000..13332 --conditions none,vision,multimodal \
  --max-time 90 --report-limits 45 \
  --shard "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}" --jobs "${SLURM_CPUS_PER_TASK}" \
  --out "results/big-shard-${SLURM_ARRAY_TASK_ID}" --quiet
