"""pmmd: training data for physical-space multi-body mesh detection."""

import os

# torch's and open3d's OpenMP runtimes busy-wait after each parallel region and then slow each other down
# (an SMPL forward right after a render takes several times as long; docs/performance.md). Passive waiting fixes it; it
# only takes effect if set before torch / open3d are first imported, hence here.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
