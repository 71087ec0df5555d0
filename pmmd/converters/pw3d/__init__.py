"""3DPW: the release's sequence pickles and images (``reader``), the built-in sample (``sample``) and
``pmmd-prepare 3dpw`` (``command``)."""
