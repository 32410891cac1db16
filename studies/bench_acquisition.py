"""Benchmark: the CPU time of one acquisition-function evaluation with its gradient.

What every step of every L-BFGS-B search of a decision pays: ``LatentUCB``, ``ProbitBALD`` and
``ProbabilityEI`` on a GP classifier fitted to 300 throws (paper space, d = 4), batches of 8
and 256 points (``b x 1 x d``), forward and backward, the median of ``--repeats`` calls in CPU
time (``time.process_time``, one thread), so a busy machine inflates it less than wall time.
Then the draws an information-directed decision starts from: ``GPClassifier.sample_paths``
of 8 paths of 512 random features (single precision), drawn from the same model.
Run it on two checkouts to compare them (``PYTHONPATH`` picks the code)::

    PYTHONPATH=. python -m studies.bench_acquisition --repeats 400

Nothing is asserted.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np
import torch


def main(argv: Sequence[str] | None = None) -> int:
    """Print the median CPU time per evaluation of each acquisition function and batch."""
    parser = argparse.ArgumentParser(prog="python -m studies.bench_acquisition")
    parser.add_argument("--repeats", type=int, default=400, help="evaluations timed per case")
    args = parser.parse_args(argv)
    from bothrow.acquisition import LatentUCB, ProbabilityEI, ProbitBALD
    from bothrow.models import GPClassifier

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    X = torch.rand(300, 4, generator=g, dtype=torch.float64)
    model = GPClassifier(dim=4).fitted(X, (X[:, 0] > 0.5).double())
    contexts = torch.rand(8, 1, generator=g, dtype=torch.float64)
    incumbents = torch.full((8,), 0.5, dtype=torch.float64)
    acqfs = {
        "ucb": LatentUCB(model, 1.0),
        "bald": ProbitBALD(model),
        "ei": ProbabilityEI(model, contexts, incumbents),
    }
    print(f"{'function':>9} {'batch':>6} {'us/eval':>8}")
    for b in (8, 256):
        Q = torch.rand(b, 1, 4, generator=g, dtype=torch.float64)
        Q[:, 0, 0] = contexts[torch.arange(b) % 8, 0]
        for name, acqf in acqfs.items():
            times = []
            for _ in range(args.repeats):
                x = Q.clone().requires_grad_(True)
                t = time.process_time()
                acqf(x).sum().backward()
                times.append(time.process_time() - t)
            print(f"{name:>9} {b:>6} {np.median(times) * 1e6:>8.0f}", flush=True)
    times = []
    for _ in range(max(1, args.repeats // 10)):
        t = time.process_time()
        model.sample_paths(g, 8, 512, precision=torch.float32)
        times.append(time.process_time() - t)
    print(f"{'paths':>9} {8:>6} {np.median(times) * 1e6:>8.0f}  (8 draws of 512 features)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
