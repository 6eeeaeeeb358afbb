"""Where experiments run in parallel: a Dask client on a LocalCluster of one-thread worker
processes on this machine, or on an existing cluster given by its scheduler address.

Runs are independent and deterministic (lockstep), so whichever worker takes one records the
same bag; `dvrk-sweep` and `dvrk-run --workers` (`runner.run_parallel`) share this set-up.
"""

from __future__ import annotations

import logging
import os
from contextlib import contextmanager

# One BLAS thread per worker: the workers are the parallelism, and oversubscribed BLAS pools
# on 2 cores cost more than they give.
SINGLE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


@contextmanager
def dask_client(workers: int = 2, scheduler: str | None = None):
    """A `dask.distributed.Client`: on `scheduler` if given, else on a LocalCluster of
    `workers` processes (closed on leaving)."""
    from dask.distributed import Client, LocalCluster

    if workers < 1:
        raise ValueError(f"workers: expected >= 1, got {workers}")
    if scheduler:
        cluster, client = None, Client(scheduler)
    else:
        os.environ.update(SINGLE_THREAD_ENV)  # inherited by the worker processes
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
