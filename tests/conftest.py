"""Test-suite settings shared by every test."""

import os

# bothrow's tensors are tiny: one thread avoids OpenMP spin-waiting on a loaded 2-core machine,
# which made small fits 10x slower.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)
