#!/bin/bash
# The merge step of prepare_array.sbatch: once every array task has succeeded (--dependency=afterok:<array job>),
# check every shard against its checksum and write manifest.json and rejects.jsonl of the shared output folder.
#
#   sbatch --dependency=afterok:$jid docs/slurm/prepare_merge.sbatch /shared/pmmd/agora_train
#
# Safe to run again (after a crash it ends with the same files; on a merged folder it writes nothing). Exit 1
# with one line naming the missing units or bad files. PMMD_PYTHON overrides the interpreter (default: python).
#SBATCH --job-name=pmmd-merge
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=01:00:00
#SBATCH --output=pmmd-merge-%j.out
set -euo pipefail

if [ "$#" -ne 1 ]; then
    echo "usage: sbatch --dependency=afterok:<array job id> $0 SHARED_FOLDER" >&2
    exit 2
fi
"${PMMD_PYTHON:-python}" -m pmmd.shards merge "$1" --no-progress
