"""Human3.6M: reader, sample writer and `pmmd-prepare h36m` command."""
