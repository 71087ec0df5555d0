#!/bin/bash
# pmmd-prepare across the nodes of a Slurm job array, into ONE output folder on storage every node mounts (NFS,
# Lustre, GPFS, BeeGFS). Array task ID converts part (ID - MIN) / STEP of COUNT (pmmd-prepare --part auto); the
# job of prepare_merge.sbatch, started once every task has succeeded, checks and merges the folder.
#
#   jid=$(sbatch --parsable --array=0-15%8 docs/slurm/prepare_array.sbatch \
#         agora --root /data/AGORA --split train --smpl-dir /data/smpl --out /shared/pmmd/agora_train)
#   sbatch --dependency=afterok:$jid docs/slurm/prepare_merge.sbatch /shared/pmmd/agora_train
#
# Arguments after the script go to pmmd-prepare as they are (the dataset, then its options, --out on the shared
# storage); not --part. The array must be one range, --array=A-B or A-B:S, throttled with %K if you like. Each
# task runs --workers $SLURM_CPUS_PER_TASK unless you pass --workers. A task that failed, was killed or requeued
# resumes from its finished shards: submit the same two commands again (finished tasks only check their shards).
# PMMD_PREPARE overrides the command (default: pmmd-prepare of the environment the job starts in).
#SBATCH --job-name=pmmd-prepare
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=8
#SBATCH --mem=32G
#SBATCH --time=12:00:00
#SBATCH --requeue
#SBATCH --output=pmmd-prepare-%A_%a.out
set -euo pipefail

if [ "$#" -eq 0 ]; then
    echo "usage: sbatch --array=0-<N-1> $0 DATASET [OPTIONS ...] --out SHARED_FOLDER" >&2
    exit 2
fi
workers=(--workers "${SLURM_CPUS_PER_TASK:-1}")
for arg in "$@"; do
    case "$arg" in
        --part | --part=*) echo "$0: do not pass --part: every array task converts its own part (--part auto)" >&2
                           exit 2 ;;
        --workers | --workers=*) workers=() ;;
    esac
done
# PMMD_PREPARE may be a command with arguments (e.g. "python -m pmmd.cli.prepare"): split on purpose;
# ${workers[@]+...}: an empty array is "unbound" under set -u in bash < 4.4
# shellcheck disable=SC2086
srun --ntasks=1 ${PMMD_PREPARE:-pmmd-prepare} "$@" --part auto ${workers[@]+"${workers[@]}"} --no-progress
