#!/bin/bash
# A multibody sweep as a Slurm job array: one shard per array task, then
# one merge. Each point is independent and deterministic, so the merged
# CSV is byte-identical to one unsharded run (tests/multibody_cli.rs).
#
#   sbatch --array=1-16 deploy/multibody-sweep.slurm
#   # when all tasks are done:
#   chainrig multibody merge --out sweep.csv sweep-shard-*.csv
#
# or let Slurm run the merge after the array:
#   jid=$(sbatch --parsable --array=1-16 deploy/multibody-sweep.slurm)
#   sbatch --dependency=afterok:$jid --wrap \
#     'chainrig multibody merge --out sweep.csv sweep-shard-*.csv'
#
#SBATCH --job-name=chainrig-multibody
#SBATCH --cpus-per-task=8
#SBATCH --time=02:00:00
#SBATCH --output=multibody-%A_%a.log

set -euo pipefail

N=${SLURM_ARRAY_TASK_COUNT:?run as an array job: sbatch --array=1-N}
K=${SLURM_ARRAY_TASK_ID:?}
# SLURM_ARRAY_TASK_COUNT counts tasks; the array must be 1..N with no gaps.

chainrig multibody \
  --preset seed \
  --speeds 2000:8000:1000 \
  --torques 60:240:60 \
  --param mu=0.25,0.35,0.45 \
  --shard "$K/$N" \
  --threads "${SLURM_CPUS_PER_TASK:-1}" \
  --quiet \
  --out "sweep-shard-$K.csv"
