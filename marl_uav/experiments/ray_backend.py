"""The Ray backend of `marl-uav sweep --backend ray`: each run is one Ray task.

* `workers` caps the tasks in flight (the next run is submitted when one finishes, `ray.wait`);
* `cpus_per_run` is each task's `num_cpus` (Ray's scheduling resource; the trainer's own thread
  count is `train.threads`);
* a local Ray instance is started with `num_cpus = ceil(workers * cpus_per_run)` (so a sweep does
  not claim every core); with `RAY_ADDRESS` set (e.g. `RAY_ADDRESS=ray://head:10001` or
  `auto`), `ray.init()` joins that cluster instead and the sweep directory must be on storage
  every node sees (each task writes its run folder itself);
* the progress bar advances as runs finish (skipped, already finished runs included);
* a run that raises is reported with its error (`SweepFailed`, after every other run has finished
  and the results of those have been written); its siblings are kept, and re-running the sweep
  retries only the failed and unfinished runs (finished runs are read back).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tqdm import tqdm

from agents.trust import allowed, call_allowing
from marl_uav.schema import ConfigError


class SweepFailed(RuntimeError):
    """Some runs of a sweep raised; the others finished and were written."""

    def __init__(self, failures: list[tuple[str, str]], results: Path) -> None:
        self.failures = failures
        self.results = results
        lines = [f"{len(failures)} run(s) failed (the other runs finished; results: {results}):"]
        lines += [f"  {run_id}: {error}" for run_id, error in failures]
        lines.append("re-run the same command to retry only the failed and unfinished runs")
        super().__init__("\n".join(lines))


def _error_line(exc: BaseException) -> str:
    """The original exception's type and message (Ray wraps it in a RayTaskError)."""
    cause = getattr(exc, "cause", None) or exc
    text = str(cause).strip().splitlines()
    return f"{type(cause).__name__}: {text[-1] if text else ''}"


def init_ray(workers: int, cpus_per_run: float) -> Any:
    try:
        import ray  # type: ignore[import-not-found, unused-ignore]
    except ImportError as exc:
        raise ConfigError(
            "--backend ray: ray is not installed; install the optional extra (pip install 'marl_uav[ray]') "
            "or use the default local process pool (--backend local)"
        ) from exc
    if not ray.is_initialized():
        if os.environ.get("RAY_ADDRESS"):
            ray.init()  # joins the cluster RAY_ADDRESS names
        else:
            ray.init(num_cpus=max(1, math.ceil(workers * cpus_per_run)), include_dashboard=False, log_to_driver=False)
    return ray


def run_ray(
    specs: list[Any],
    sweep_dir: Path,
    run: Callable[..., dict[str, Any]],
    fns: tuple[Any, Any, Any],
    *,
    workers: int,
    cpus_per_run: float = 1.0,
    progress: bool = True,
) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """`run(spec, sweep_dir, *fns)` of every spec as a Ray task (the sweep's `runner.run_one`), at
    most `workers` at a time; returns (records of the finished runs, [(run id, error)] of the
    failed ones)."""
    if not cpus_per_run > 0:
        raise ConfigError(f"--cpus-per-run: must be > 0, got {cpus_per_run}")
    ray = init_ray(workers, cpus_per_run)
    task = ray.remote(num_cpus=cpus_per_run, max_retries=0)(call_allowing)
    trusted = allowed()  # a Ray worker starts with no trust of its own: hand it the sweep's
    pending = list(specs)
    running: dict[Any, Any] = {}
    records: list[dict[str, Any]] = []
    failures: list[tuple[str, str]] = []
    bar = tqdm(total=len(specs), desc="sweep (ray)", unit="run", disable=not progress, dynamic_ncols=True)
    try:
        while pending or running:
            while pending and len(running) < workers:
                spec = pending.pop(0)
                running[task.remote(trusted, run, spec, str(sweep_dir), *fns)] = spec
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                spec = running.pop(ref)
                try:
                    records.append(ray.get(ref))
                except Exception as exc:  # a run's own error: report it, keep the others going
                    failures.append((spec.run_id, _error_line(exc)))
                    bar.set_postfix(failed=len(failures))
                bar.update()
    finally:
        bar.close()
    return records, failures
