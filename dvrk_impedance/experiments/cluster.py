"""Where experiments run in parallel: a Dask client on a LocalCluster of one-thread worker
processes on this machine, or on an existing cluster given by its scheduler address.

Runs are independent and deterministic (lockstep), so whichever worker takes one records the
same bag; `dvrk-sweep` and `dvrk-run --workers` share this set-up, and `run_parallel` runs
scenarios on it.
"""

from __future__ import annotations

import logging
import os
from contextlib import contextmanager
from pathlib import Path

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


def _finish_task(scenario, recorded, work, ros_domains, keyframes) -> dict:
    from dvrk_impedance.experiments.runner import finish_scenario

    return finish_scenario(
        scenario, [bag for bag, _ in recorded], work,
        run_seconds=sum(seconds for _, seconds in recorded), ros_domains=ros_domains,
        log=lambda *_: None, keyframes=keyframes,
    )  # fmt: skip


def run_parallel(
    plans,
    out: Path,
    client,
    *,
    bags_dir: Path,
    engine: str,
    domains=None,
    keyframes=True,
    log=print,
) -> list[dict]:
    """Every run of every scenario in `plans` as a task on `client` (Dask), each scenario's
    evaluation a task after its runs; results in the order of `plans`. Progress and each
    verdict are logged as they come."""
    from dask.distributed import as_completed

    from dvrk_impedance.experiments.runner import (
        describe_domains,
        plan_runs,
        record_run,
        run_environment,
        verdict,
    )

    env, finishes, labels = run_environment(), [], {}
    for scenario in plans:
        work, bags, run_domains = plan_runs(scenario, out, bags_dir, engine, domains)
        if run_domains:
            log(f"  {scenario.name}: ROS domains: {describe_domains(run_domains)}")
        recorded = []
        for k, (run, bag) in enumerate(zip(scenario.runs, bags, strict=True)):
            domain = run_domains[k] if run_domains else None
            # The longest runs first (a teleoperation run steps two arms): no long run is
            # left alone at the end while the other workers idle.
            cost = run.duration * (2.0 if run.teleop is not None else 1.0)
            future = client.submit(
                record_run, run, bag, engine, work, env, domain, pure=False, priority=cost
            )
            labels[future] = f"{scenario.name} {run.label}"
            recorded.append(future)
        finish = client.submit(
            _finish_task, scenario, recorded, work, run_domains, keyframes, pure=False,
            priority=-1,
        )  # fmt: skip
        labels[finish] = f"{scenario.name}: evaluated"
        finishes.append(finish)
    for done, future in enumerate(as_completed(list(labels)), 1):
        result = future.result()  # a run's error stops here, with its own type
        log(f"  [{done}/{len(labels)}] {labels[future]}")
        if future in finishes:
            log(verdict(result))
    return [future.result() for future in finishes]
