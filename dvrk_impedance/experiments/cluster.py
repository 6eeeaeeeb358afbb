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
# A local cluster runs with no dashboard, so nobody reads the workers' statistical profile:
# its sampling thread took the GIL every 10 ms from the run in progress (dvrk-run --all took
# 5 % less CPU without it).
LOCAL_CONFIG = {"distributed.worker.profile.enabled": False}


@contextmanager
def dask_client(workers: int = 2, scheduler: str | None = None):
    """A `dask.distributed.Client`: on `scheduler` if given, else on a LocalCluster of
    `workers` processes (closed on leaving)."""
    import dask
    from dask.distributed import Client, LocalCluster

    if workers < 1:
        raise ValueError(f"workers: expected >= 1, got {workers}")
    if scheduler:
        cluster, client = None, Client(scheduler)
    else:
        os.environ.update(SINGLE_THREAD_ENV)  # inherited by the worker processes
        with dask.config.set(LOCAL_CONFIG):  # handed to the workers as they start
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
