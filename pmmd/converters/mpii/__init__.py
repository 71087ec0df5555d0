"""MPII Human Pose with EFT / CLIFF pseudo-GT meshes (``pmmd-prepare mpii``)."""
