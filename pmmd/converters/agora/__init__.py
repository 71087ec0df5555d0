"""AGORA: the release's dataframes, fits and images (``reader``), the built-in sample (``sample``) and
``pmmd-prepare agora`` (``command``)."""
