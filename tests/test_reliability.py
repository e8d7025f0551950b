"""Issue 23's reliability items, one test each: a valid option that crashed training
(shadowing), resumed logs that differed, the run-directory lock, orphaned sweep workers, leaked
temp files, and the API errors the first hardening round missed (the config and file cases are
rows of `tests/hardening_cases.py`)."""

from __future__ import annotations

import contextlib
import csv
import io
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from marl_uav.training import trainer as trainer_mod
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import train

from .conftest import TINY_TRAIN as TINY

SHADOW = [*TINY, "scenario.channel.shadowing_db=4"]


def _log(run: Path) -> list[dict[str, str]]:
    with (run / "log.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_item1_a_run_with_shadowing_trains_and_evaluates(tmp_path: Path) -> None:
    from marl_uav.runs.evaluate import evaluate_run

    out = train(load_run_config(None, SHADOW), tmp_path / "run", progress=False)
    assert [int(r["episode"]) for r in _log(out)] == list(range(6))
    ev = evaluate_run(out)
    assert 0.0 <= ev.metrics["accuracy"] <= 1.0


class _Killed(Exception):
    pass


def test_item6_a_resumed_log_equals_the_uninterrupted_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Diagnostics every 4 episodes, a kill after the checkpoint at 3: the resumed rows 3 … 5
    repeat episode 0's diagnostics exactly as the uninterrupted run's do (not NaN)."""
    ov = [*TINY, "train.diagnostics_every=4"]
    cfg = load_run_config(None, ov)
    whole = train(cfg, tmp_path / "whole", progress=False)

    def kill(done: int) -> None:
        if done == 3:
            raise _Killed

    monkeypatch.setattr(trainer_mod, "_after_chunk", kill)
    with pytest.raises(_Killed):
        train(cfg, tmp_path / "cut", progress=False)
    monkeypatch.setattr(trainer_mod, "_after_chunk", lambda done: None)
    cut = train(cfg, tmp_path / "cut", resume=True, progress=False)
    drop = {"wall_s"}
    a = [{k: v for k, v in r.items() if k not in drop} for r in _log(whole)]
    b = [{k: v for k, v in r.items() if k not in drop} for r in _log(cut)]
    assert a == b
    assert all(r["critic_rank_corr"] != "nan" for r in b[3:])


# -- item 3: one writer per run / sweep directory ---------------------------------------------------
_HOLD = """
import sys, time
from marl_uav.locks import dir_lock
with dir_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(60)
"""


def _holder(out: Path) -> subprocess.Popen[str]:
    p = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "held"
    return p


def _cli(argv: list[str]) -> tuple[int, str]:
    from marl_uav.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue()


@pytest.mark.slow
@pytest.mark.parametrize("command", ["train", "train --resume", "run", "sweep", "evaluate"])
def test_item3_a_second_writer_gets_one_line_at_once_and_a_killed_one_leaves_no_lock(
    tmp_path: Path, command: str
) -> None:
    out = tmp_path / "d"
    ov = [x for s in TINY for x in ("--set", s)]
    if command == "evaluate":
        train(load_run_config(None, TINY), out, progress=False)
        argv = ["evaluate", str(out), "--episodes", "2"]
    elif command == "sweep":
        exp = tmp_path / "exp.yaml"
        exp.write_text(yaml.safe_dump({"name": "t", "methods": ["ft"], "seeds": [0], "overrides": TINY}))
        argv = ["sweep", "--config", str(exp), "--out", str(out), "--no-progress"]
    else:
        argv = [*command.split(), "--out", str(out), "--no-progress", *ov]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    holder = _holder(out)
    try:
        t0 = time.perf_counter()
        rc, err = _cli(argv)
        took = time.perf_counter() - t0
    finally:
        holder.kill()  # kill -9: the OS drops the lock
        holder.wait()
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "in use by another marl-uav command" in lines[0], err
    assert f"pid {holder.pid}" in lines[0]
    assert took < 5.0  # at once: before the world, the learner or a table is built
    assert sorted(p.name for p in tmp_path.rglob("*") if not p.name.endswith(".lock")) == before
    rc, err = _cli(argv)  # the killed holder left its file, not its lock
    assert rc == 0, err
    assert not list(tmp_path.rglob("*.lock"))


@pytest.mark.slow
def test_item3_two_trains_started_together_one_wins_the_other_fails_before_any_work(tmp_path: Path) -> None:
    out = tmp_path / "d"
    argv = [sys.executable, "-m", "marl_uav.cli", "train", "--out", str(out), "--no-progress"]
    longer = [s.replace("train.episodes=6", "train.episodes=100") for s in TINY]  # both surely overlap
    argv += [x for s in longer for x in ("--set", s)]
    procs = [subprocess.Popen(argv, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(), p.stderr.read() if p.stderr else "") for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 2], results
    loser = next(err for rc, err in results if rc == 2)
    assert "in use by another marl-uav command" in loser and len(loser.strip().splitlines()) == 1
    assert [int(r["episode"]) for r in _log(out)] == list(range(100))


# -- item 5: temp files of a killed checkpoint write ----------------------------------------------
_KILL_IN_WRITE = """
import os, signal, sys
import marl_uav.files as files
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import train
real = files.os.replace
class _Os:
    def __getattr__(self, name):
        return getattr(os, name)
    @staticmethod
    def replace(src, dst):
        prev = os.path.join(os.path.dirname(dst), "checkpoint.prev.pt")
        if str(dst).endswith("checkpoint.pt") and os.path.exists(prev):  # the second checkpoint
            os.kill(os.getpid(), signal.SIGKILL)
        return real(src, dst)
files.os = _Os()
train(load_run_config(None, sys.argv[2:]), sys.argv[1], progress=False)
"""


@pytest.mark.slow
def test_item5_temp_files_of_killed_checkpoint_writes_are_removed_on_resume_and_only_ours(tmp_path: Path) -> None:
    from marl_uav.files import TEMP_PREFIX

    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-c", _KILL_IN_WRITE, str(out), *TINY], capture_output=True, text=True)
    assert p.returncode == -9, p.stderr
    left = [q.name for q in out.iterdir() if q.name.startswith(TEMP_PREFIX)]
    assert len(left) == 1 and "checkpoint.pt" in left[0]
    foreign = [out / ".checkpoint.pt.abc123.pt", out / ".notes.tmp", out / "marl_uav-tmp.keep"]
    for f in foreign:
        f.write_text("not ours")
    train(load_run_config(None, TINY), out, resume=True, progress=False)
    assert not [q.name for q in out.iterdir() if q.name.startswith(TEMP_PREFIX)]
    assert all(f.read_text() == "not ours" for f in foreign)


# -- item 4: pool workers die with the sweep -------------------------------------------------------
def _children(pid: int) -> set[int]:
    """Every live descendant of `pid` (from /proc)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if fields[0] != "Z":
                parent[int(d.name)] = int(fields[1])
    out: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out.update(kids)
        todo += kids
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process tree from /proc")
def test_item4_killing_the_sweep_kills_its_pool_workers_within_a_second(tmp_path: Path) -> None:
    exp = tmp_path / "exp.yaml"
    long = [s.replace("train.episodes=6", "train.episodes=400") for s in TINY]
    exp.write_text(yaml.safe_dump({"name": "t", "methods": ["ft", "hdrl"], "seeds": [0], "overrides": long}))
    argv = [sys.executable, "-m", "marl_uav.cli", "sweep", "--config", str(exp), "--out", str(tmp_path / "s")]
    parent = subprocess.Popen([*argv, "--workers", "2", "--no-progress"], stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        kids: set[int] = set()
        runs = tmp_path / "s" / "runs"
        while time.monotonic() < deadline and not (runs.is_dir() and len(list(runs.iterdir())) >= 2):
            time.sleep(0.1)  # until both workers are writing their runs
        kids = _children(parent.pid)
        assert len(kids) >= 3, kids  # 2 workers and the resource tracker
        parent.kill()
        parent.wait()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0 and any(_alive(k) for k in kids):
            time.sleep(0.05)
        alive = [k for k in kids if _alive(k)]
    finally:
        for k in _children(parent.pid) | kids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(k, 9)
    assert not alive, f"children outlived the killed sweep by more than a second: {alive}"


# -- item 2: with shadowing, observations and the state stay in their declared spaces -----------------
@pytest.mark.parametrize("extra", [False, True])
def test_item2_shadowing_observations_and_state_stay_inside_their_spaces(extra: bool) -> None:
    import numpy as np

    import marl_uav

    ov = ["data.table=synthetic", "data.synthetic_samples=200", "channel.shadowing_db=4"]
    ov.append(f"observation.extra_features={str(extra).lower()}")
    env = marl_uav.parallel_env(overrides=ov)
    outside = 0
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        while env.agents:
            st = env.state()
            outside += not env.state_space.contains(st)
            outside += sum(not env.observation_space(a).contains(o) for a, o in obs.items())
            acts = {a: env.action_space(a).sample() for a in env.agents}
            acts["uav"] = np.array([rng.uniform(-np.pi, np.pi)], np.float32)
            obs, *_ = env.step(acts)
    assert outside == 0
