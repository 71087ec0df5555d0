"""pmmd: training data for physical-space multi-body mesh detection."""

from . import runtime

runtime.omp_passive_wait()  # before torch / open3d are first imported, hence here

__version__ = "0.1.0"
