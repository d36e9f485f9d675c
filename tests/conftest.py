"""Shared pytest configuration."""

import os

# BLAS threads only add noise on the small matrices this project uses.
os.environ.setdefault("OMP_NUM_THREADS", "1")
