#!/usr/bin/env bash
# What a GPU must confirm, in one command (at most 10 minutes on one card): the full model's bf16 step, maps:
# deferred drawn on the GPU against the CPU loader, cp_roi_align against torchvision's CUDA roi_align, and a short
# learning run, printed as one table (benchmarks/gpu_check.py says what each row is).
#   bash benchmarks/gpu_check.sh [--dry-run] [--steps 60] [--batch 8] [--out DIR]
# --dry-run checks the script on the CPU (the tests run it); run from the repository root or anywhere.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
python="${PMMD_PYTHON:-$here/../.venv/bin/python}"
[ -x "$python" ] || python="$(command -v python3)"
exec "$python" "$here/gpu_check.py" "$@"
