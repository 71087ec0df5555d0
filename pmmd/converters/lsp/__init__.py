"""Leeds Sports Pose (``pmmd-prepare lsp``)."""
