"""MPI-INF-3DHP: the release's annot.mat / camera.calibration / AVI videos and the test set's MAT v7.3 files
(``reader``), the built-in sample (``sample``) and ``pmmd-prepare mpi-inf-3dhp`` (``command``)."""
