"""pmmd: training data for physical-space multi-body mesh detection."""

__version__ = "0.1.0"
