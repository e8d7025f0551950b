"""`marl-uav sweep --backend ray` on a real (local) Ray instance: the workers cap, per-run CPUs,
progress as runs finish, a failed run reported while the others finish and are kept, and the
same results as the local pool. Needs core `ray` (the `ray` extra; CI installs it)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import pytest

from marl_uav.experiments.runner import RESULT, run_sweep
from tests.test_experiments import _exp, fake_load, fake_train

ray = pytest.importorskip("ray")
ROOT = Path(__file__).parents[1]


@pytest.fixture(scope="module", autouse=True)
def _ray():
    # 4 CPUs, so Ray itself would run 4 tasks at once: the cap below is the sweep's, not Ray's.
    ray.init(
        num_cpus=4, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": {"PYTHONPATH": str(ROOT)}}
    )  # workers import tests.test_experiments
    yield
    ray.shutdown()


def slow_train(cfg: Any, out_dir: Path, *, resume: bool = True, progress: bool = False) -> Path:
    """fake_train that records how many runs are in flight at once (marker files): it waits (up
    to 30 s) until SWEEP_TARGET runs are in flight, so the overlap does not depend on timing."""
    live = Path(os.environ["SWEEP_LIVE_DIR"])
    me = live / f"{os.getpid()}-{time.monotonic_ns()}"
    me.touch()
    try:
        deadline = time.monotonic() + 30
        while len(list(live.iterdir())) < int(os.environ["SWEEP_TARGET"]) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
        (live.parent / "seen.txt").open("a").write(f"{len(list(live.iterdir()))}\n")
        return fake_train(cfg, out_dir, resume=resume, progress=progress)
    finally:
        me.unlink()


def failing_train(cfg: Any, out_dir: Path, *, resume: bool = True, progress: bool = False) -> Path:
    if cfg.train.loop.seed == 1 and cfg.method == "gi":
        raise RuntimeError("diverged: NaN loss at episode 7")
    return fake_train(cfg, out_dir, resume=resume, progress=progress)


@pytest.mark.parametrize("workers", [1, 2])
def test_workers_caps_the_tasks_in_flight(tmp_path: Path, workers: int, capsys: pytest.CaptureFixture[str]) -> None:
    live = tmp_path / "live"
    live.mkdir()
    exp = _exp(methods=("gi",), seeds=(0, 1, 2, 3), grid=())
    remote_train = _with_env(slow_train, {"SWEEP_LIVE_DIR": str(live), "SWEEP_TARGET": str(workers)})
    res = run_sweep(
        exp, tmp_path / "s", backend="ray", workers=workers, train_fn=remote_train, load_fn=fake_load, progress=True
    )
    seen = [int(x) for x in (tmp_path / "seen.txt").read_text().split()]
    # never more than `workers` in flight (Ray alone would run 4), and the cap is used
    assert len(seen) == 4 and max(seen) == workers
    assert json.loads(res.read_text())["runs_finished"] == 4
    err = capsys.readouterr().err
    assert "sweep (ray)" in err and "4/4" in err  # the bar advanced as runs finished


def _with_env(fn: Any, env: dict[str, str]) -> Any:
    """fn with env vars set in the Ray worker (tasks do not inherit the driver's monkeypatched env)."""

    def wrapped(*args: Any, **kwargs: Any) -> Any:
        os.environ.update(env)
        return fn(*args, **kwargs)

    return wrapped


def test_a_failed_run_is_reported_and_the_others_are_kept(tmp_path: Path) -> None:
    from marl_uav.experiments.ray_backend import SweepFailed

    exp = _exp(methods=("ft", "gi"), seeds=(0, 1), grid=())
    with pytest.raises(SweepFailed) as info:
        run_sweep(
            exp,
            tmp_path,
            backend="ray",
            workers=2,
            cpus_per_run=0.5,
            train_fn=failing_train,
            load_fn=fake_load,
            progress=False,
        )
    ((run_id, error),) = info.value.failures
    assert run_id == "gi__default__seed1"
    assert error == "RuntimeError: diverged: NaN loss at episode 7"
    assert "1 run(s) failed" in str(info.value) and run_id in str(info.value)
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["runs_finished"] == 3 and data["runs_planned"] == 4
    assert len(list(tmp_path.glob(f"runs/*/{RESULT}"))) == 3
    # re-running retries only the failed run (the finished ones are read back, not retrained)
    res = run_sweep(exp, tmp_path, backend="ray", workers=2, train_fn=fake_train, load_fn=fake_load, progress=False)
    assert json.loads(res.read_text())["runs_finished"] == 4
    calls = sorted((p.parent.parent.name, p.read_text()) for p in tmp_path.glob("runs/*/train/calls.txt"))
    assert [c for _, c in calls] == ["x"] * 4


def test_ray_results_equal_the_local_pool(tmp_path: Path) -> None:
    exp = _exp(methods=("ft", "gi"), seeds=(0,), grid=())
    a = run_sweep(exp, tmp_path / "local", train_fn=fake_train, load_fn=fake_load, progress=False)
    b = run_sweep(
        exp, tmp_path / "ray", backend="ray", workers=2, train_fn=fake_train, load_fn=fake_load, progress=False
    )
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["groups"] == rb["groups"] and ra["runs"] == rb["runs"]


def test_bad_cpus_per_run_is_named(tmp_path: Path) -> None:
    from marl_uav.schema import ConfigError

    with pytest.raises(ConfigError, match="--cpus-per-run"):
        run_sweep(
            _exp(), tmp_path, backend="ray", cpus_per_run=0, train_fn=fake_train, load_fn=fake_load, progress=False
        )
