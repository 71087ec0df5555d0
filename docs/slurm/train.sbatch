#!/bin/bash
# pmmd-train on Slurm, requeued until the run is done: one task per GPU (srun starts the ranks; RANK, WORLD_SIZE
# and LOCAL_RANK come from Slurm's SLURM_PROCID, SLURM_NTASKS and SLURM_LOCALID), every node on a shared RUN_DIR.
#
#   sbatch docs/slurm/train.sbatch runs/step2 train_step2 --init runs/step1 --data agora=/shared/agora_train \
#       --data 3dpw=/shared/3dpw_train data.num_workers=7
#
# RUN_DIR first, then pmmd-train's RECIPE and options. A requeued job runs `RECIPE --resume --out RUN_DIR`, which
# restores the options and the shard folders from RUN_DIR/run.json. 120 s before the time limit Slurm sends
# SIGUSR1 to this script (--signal=B:USR1@120), which passes it to srun, which passes it to every rank: each rank
# checkpoints at the next step boundary (all at the same step) and exits with status 75, and the script requeues
# the job. Slurm's preemption (SIGTERM) ends the same way. Any other status ends the job with it. PMMD_PYTHON
# overrides the interpreter (default: python), MASTER_PORT the rendezvous port (default: 29500).
#SBATCH --job-name=pmmd-train
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=8
#SBATCH --gpus-per-node=8
#SBATCH --cpus-per-task=8
#SBATCH --time=24:00:00
#SBATCH --signal=B:USR1@120
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=pmmd-train-%j.out
set -uo pipefail

if [ "$#" -lt 2 ]; then
    echo "usage: sbatch $0 RUN_DIR RECIPE [pmmd-train options ...]" >&2
    exit 2
fi
run_dir=$1
recipe=$2
shift 2
if [ -f "$run_dir/config.yaml" ]; then
    args=("$recipe" --resume --out "$run_dir")
else
    args=("$recipe" "$@" --out "$run_dir")
fi
MASTER_ADDR=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
export MASTER_ADDR MASTER_PORT=${MASTER_PORT:-29500}

srun bash -c 'RANK=$SLURM_PROCID WORLD_SIZE=$SLURM_NTASKS LOCAL_RANK=$SLURM_LOCALID exec "$0" -m pmmd.cli.train "$@"' \
    "${PMMD_PYTHON:-python}" "${args[@]}" --no-progress &
pid=$!
trap 'kill -USR1 "$pid"' USR1
trap 'kill -TERM "$pid"' TERM
while true; do
    wait "$pid"
    status=$?
    kill -0 "$pid" 2>/dev/null || break  # a trapped signal interrupted the wait: wait for the ranks again
done
if [ "$status" -eq 75 ]; then
    scontrol requeue "$SLURM_JOB_ID"
fi
exit "$status"
