"""Determinism of training: same seed ⇒ same parameters; kill-and-resume ⇒ the same parameters
as an uninterrupted run; checkpoints load with weights_only=True; the replay's reward terms rebuild the sim's
reward."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.learned import ExplorationNoise
from marl_uav.schema import ConfigError
from marl_uav.sim.rng import stream
from marl_uav.training import trainer as trainer_mod
from marl_uav.training.collector import Exploration, collect_batched
from marl_uav.training.config import load_run_config
from marl_uav.training.rundir import CHECKPOINT
from marl_uav.training.trainer import _Run, train

from .conftest import TINY_RUN_SCENARIO

TINY = [
    *TINY_RUN_SCENARIO,
    "train.episodes=8",
    "train.warmup_episodes=2",
    "train.batch_episodes=2",
    "train.replay_episodes=5",
    "train.checkpoint_every=2",
    "train.tensorboard=false",
]


def _hash(run_dir: Path) -> str:
    return json.loads((run_dir / "metrics.json").read_text())["training"]["parameter_hash"]


def test_same_seed_same_parameters_and_other_seed_differs(tmp_path: Path) -> None:
    cfg = load_run_config(None, TINY)
    a = _hash(train(cfg, tmp_path / "a", progress=False))
    b = _hash(train(cfg, tmp_path / "b", progress=False))
    c = _hash(train(load_run_config(None, [*TINY, "train.seed=1"]), tmp_path / "c", progress=False))
    assert a == b
    assert a != c


class _Killed(Exception):
    pass


@pytest.mark.parametrize("extra", [[], ["train.constraint=lagrangian", "train.episodes_per_collect=2"]])
def test_kill_and_resume_is_bit_identical(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, extra: list[str]) -> None:
    cfg = load_run_config(None, [*TINY, *extra])
    whole = _hash(train(cfg, tmp_path / "whole", progress=False))

    def kill(done: int) -> None:
        if done >= 5:  # after the checkpoint at 4, before the one at 6: work since 4 is lost
            raise _Killed

    monkeypatch.setattr(trainer_mod, "_after_chunk", kill)
    with pytest.raises(_Killed):
        train(cfg, tmp_path / "killed", progress=False)
    monkeypatch.undo()
    with pytest.raises(ConfigError, match="--resume"):
        train(cfg, tmp_path / "killed", progress=False)
    resumed = train(cfg, tmp_path / "killed", resume=True, progress=False)
    assert _hash(resumed) == whole
    rows = (resumed / "log.csv").read_text().strip().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(8))


def test_resume_refuses_a_different_config(tmp_path: Path) -> None:
    cfg = load_run_config(None, TINY)
    train(cfg, tmp_path / "r", progress=False)
    with pytest.raises(ConfigError, match="train.optim.lr_critic"):
        train(load_run_config(None, [*TINY, "train.lr_critic=0.01"]), tmp_path / "r", resume=True, progress=False)


def test_checkpoint_loads_with_weights_only(tmp_path: Path) -> None:
    out = train(load_run_config(None, TINY), tmp_path / "w", progress=False)
    state = torch.load(out / CHECKPOINT, weights_only=True)
    assert state["episode"] == 8
    assert {"learner", "replay", "rng", "lambda", "config"} <= set(state)
    assert torch.load(out / "policy.pt", weights_only=True).keys() == {"uav", "inference"}


def test_replay_reward_terms_rebuild_the_sim_reward() -> None:
    from marl_uav.sim import advance, decide, reset

    cfg = load_run_config(None, TINY)
    run = _Run(cfg)
    batch, _ = collect_batched(
        run.world,
        run.actors.frozen(),
        [7, 8],
        Exploration(0.5, 0.5, 0.1),
        ExplorationNoise(stream(1, "x")),
        critic_state=False,
    )
    # Replay the recorded actions through the sim and compare its reward with r_inf − λ·dev.
    st = reset(run.world, [7, 8])
    lam = cfg.scenario.reward.deviation_weight
    sch = run.world.schedule
    for n in range(run.world.num_slots):
        if sch.is_decision_N[n]:
            p = sch.period_of(n)
            sel = batch.xi_BPK[:, p] > 0
            decide(run.world, st, sel, np.where(sel, batch.zom_BPKW[:, p].argmax(-1), 0))
        res = advance(run.world, st, batch.theta_BN[:, n].astype(np.float64))
        rebuilt = batch.r_inf_BN[:, n].astype(np.float64) - lam * batch.dev_km2_BN[:, n].astype(np.float64)
        np.testing.assert_allclose(rebuilt, res.reward_B, rtol=1e-5, atol=1e-6)


def test_training_flushes_subnormals_inside_and_restores_after(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Subnormals (which slowed long runs ~40 %) are flushed while training and only then."""
    sub = torch.tensor([1e-40], dtype=torch.float32)
    if not torch.set_flush_denormal(True):
        pytest.skip("this CPU cannot flush subnormals")
    torch.set_flush_denormal(False)
    seen: list[float] = []
    monkeypatch.setattr(trainer_mod, "_after_chunk", lambda done: seen.append(float(sub * 1.0)))
    train(load_run_config(None, TINY), tmp_path / "run", progress=False)
    assert seen and all(v == 0.0 for v in seen)  # flushed during the loop
    assert float(sub * 1.0) > 0.0  # torch's default again afterwards
