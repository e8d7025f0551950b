"""Issue 11's hardening, tested: every case of `tests/hardening_cases.py` (one test per case
class: env actions, env resets, the sim API, configs, tables, checkpoints, the file system, and
failed commands that must leave nothing behind) gives its expected result; a rejected action
changes nothing and a corrected retry plays on as if nothing happened; a run made non-finite
stops with one line and resumes from its last good checkpoint; a truncated latest checkpoint
falls back to the previous one; a torn log line is dropped on resume."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch

import marl_uav
from marl_uav.cli import main
from marl_uav.hdrl.learner import Learner
from marl_uav.training import trainer as trainer_mod
from marl_uav.training.checkpoint import load_checkpoint
from marl_uav.training.config import load_run_config
from marl_uav.training.rundir import CHECKPOINT, PREVIOUS, NonFiniteError, staging_path
from marl_uav.training.trainer import train

from .hardening_cases import SCEN, TINY, _nan_critic_loss, aec_snapshot, all_cases, classify, sets

CASES = all_cases()
CLASSES = sorted({c.cls for c in CASES})
SLOW_CLASSES = {"limits"}
"""The classes whose cases train end to end (about a minute): marked `slow`."""


@pytest.mark.parametrize("cls", [pytest.param(c, marks=pytest.mark.slow) if c in SLOW_CLASSES else c for c in CLASSES])
def test_every_case_of_the_class_gives_its_expected_result(cls: str) -> None:
    wrong = [(c.name, got, c.expect) for c in CASES if c.cls == cls and (got := classify(c)) != c.expect]
    assert not wrong, "\n".join(f"{name}: got {got}, expected {exp}" for name, got, exp in wrong)


def test_the_slow_classes_are_case_classes() -> None:
    assert SLOW_CLASSES <= set(CLASSES), SLOW_CLASSES - set(CLASSES)


def _play(env, actions: list) -> list[float]:
    rewards = []
    for a in actions:
        env.step(a(env))
        rewards.append(env._cumulative_rewards[env.agent_selection] if env.agents else 0.0)
    return rewards


def _policy(env):
    a = env.agent_selection
    if a == "uav":
        return np.array([0.7], np.float32)
    if a == "router":
        return np.array([0.2, 0.9, 0.5], np.float32)
    return 2


def test_a_rejected_action_changes_nothing_and_a_retry_plays_on_bit_identically() -> None:
    clean, retried = marl_uav.raw_env(overrides=SCEN), marl_uav.raw_env(overrides=SCEN)
    clean.reset(seed=4)
    retried.reset(seed=4)
    bad = {"uav": np.array([np.nan], np.float32), "router": np.array([np.inf, 0, 0], np.float32)}
    steps = 0
    while clean.agents:
        a = clean.agent_selection
        before = aec_snapshot(retried)
        with pytest.raises(ValueError, match="only valid action is None" if clean.terminations[a] else f"^{a}:"):
            retried.step(bad.get(a, 99))
        assert aec_snapshot(retried) == before  # rewards, cumulative rewards, infos, turn, sim state
        action = None if clean.terminations[a] else _policy(clean)
        clean.step(action)
        retried.step(action)
        assert aec_snapshot(retried) == aec_snapshot(clean)
        steps += 1
    assert steps > clean.world.num_slots


def _tiny(*extra: str):
    return load_run_config(None, [*TINY, *extra])


def test_a_non_finite_run_stops_with_one_line_and_resumes_from_its_last_good_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    ref = train(_tiny(), tmp_path / "ref", progress=False)
    original = Learner.update

    def blow_up(self, *args, **kwargs):  # an update that leaves a NaN in the critic (from update 5 on)
        stats = original(self, *args, **kwargs)
        if self.updates >= 5:
            with torch.no_grad():
                next(self.critics.parameters()).view(-1)[0] = float("nan")
        return stats

    monkeypatch.setattr(Learner, "update", blow_up)
    out = tmp_path / "run"
    with pytest.raises(NonFiniteError, match=r"parameter critics\..* is non-finite"):
        train(_tiny(), out, progress=False)
    assert load_checkpoint(out / CHECKPOINT)["episode"] == 3  # the last good one, untouched
    assert not (out / "policy.pt").exists()
    # at the command line: one line, exit status 2
    assert main(["train", "--out", str(out), "--resume", "--no-progress", *sets(TINY)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "non-finite" in err[0] and "--resume continues from it" in err[0]
    monkeypatch.setattr(Learner, "update", original)
    train(_tiny(), out, resume=True, progress=False)
    assert _hash(out) == _hash(ref)
    assert _episodes(out) == list(range(6))


def test_a_run_non_finite_before_its_first_checkpoint_leaves_nothing(tmp_path: Path) -> None:
    with _nan_critic_loss(), pytest.raises(NonFiniteError, match="critic_loss is nan.*nothing was kept"):
        train(_tiny(), tmp_path / "new" / "run", progress=False)
    assert list(tmp_path.iterdir()) == []


def _hash(run: Path) -> str:
    import json

    return json.loads((run / "metrics.json").read_text())["training"]["parameter_hash"]


def _episodes(run: Path) -> list[int]:
    with (run / "log.csv").open() as fh:
        return [int(r["episode"]) for r in csv.DictReader(fh)]


def test_a_truncated_latest_checkpoint_falls_back_to_the_previous_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ref = train(_tiny("train.episodes=9"), tmp_path / "ref", progress=False)
    out = train(_tiny(), tmp_path / "run", progress=False)
    assert load_checkpoint(out / PREVIOUS)["episode"] == 3
    latest = out / CHECKPOINT
    latest.write_bytes(latest.read_bytes()[: latest.stat().st_size // 2])
    with (out / "log.csv").open("a") as fh:
        fh.write("6,-1.5,0.2")  # a torn last line, as a kill mid-write leaves it
    train(_tiny("train.episodes=9"), out, resume=True, progress=False)
    assert "using the previous checkpoint" in capsys.readouterr().err
    assert _hash(out) == _hash(ref)
    assert _episodes(out) == list(range(9))
    assert load_checkpoint(out / CHECKPOINT)["episode"] == 9
    assert load_checkpoint(out / PREVIOUS)["episode"] == 6


def test_a_killed_run_before_its_first_checkpoint_is_staged_and_cleaned(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    class Kill(BaseException):
        pass

    def kill(done: int) -> None:
        if done == 2:
            assert staging_path(tmp_path / "run").is_dir() and not (tmp_path / "run").exists()
            raise Kill

    monkeypatch.setattr(trainer_mod, "_after_chunk", kill)
    with pytest.raises(Kill):
        train(_tiny(), tmp_path / "run", progress=False)
    assert list(tmp_path.iterdir()) == []  # the staging directory went with the failure
    staging_path(tmp_path / "run").mkdir()  # as a kill -9 leaves it
    monkeypatch.setattr(trainer_mod, "_after_chunk", lambda done: None)
    train(_tiny(), tmp_path / "run", progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    from marl_uav.schema import ConfigError

    with pytest.raises(ConfigError, match="finite"):
        main(["--debug", "train", "--out", str(tmp_path / "r"), "--set", "train.lr_actor=.nan"])
    with pytest.raises(ConfigError, match="finite"):
        main(["train", "--out", str(tmp_path / "r"), "--set", "train.lr_actor=.inf", "--debug"])
    assert not (tmp_path / "r").exists()
