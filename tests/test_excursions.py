"""`train.excursion_share` (ours): a share of the training chunks flies an excursion — the UAV
heads for a random point of the area and circles over it (`FlyTo`) — instead of the UAV actor, so
the critic sees flights an actor on its duty never flies. Drawn per chunk from its own stream."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from marl_uav.hdrl.replay import EpisodeReplay
from marl_uav.schema import ConfigError
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import excursion_target, train

from .conftest import TINY_TRAIN


def test_excursion_targets_are_drawn_per_chunk_over_the_area() -> None:
    off = load_run_config(None, TINY_TRAIN)
    assert all(excursion_target(off, e) is None for e in range(50))
    every = load_run_config(None, [*TINY_TRAIN, "train.excursion_share=1.0"])
    a = every.scenario.area
    pts = np.array([excursion_target(every, e) for e in range(200)])
    assert np.all((pts[:, 0] >= a.x_min) & (pts[:, 0] <= a.x_max) & (pts[:, 1] >= a.y_min) & (pts[:, 1] <= a.y_max))
    assert len({tuple(p) for p in pts}) == 200  # a fresh point per chunk
    assert excursion_target(every, 7) == excursion_target(every, 7)  # stateless: a resumed run draws the same
    reseeded = load_run_config(None, [*TINY_TRAIN, "train.excursion_share=1.0", "train.seed=1"])
    assert excursion_target(reseeded, 7) != excursion_target(every, 7)
    half = load_run_config(None, [*TINY_TRAIN, "train.excursion_share=0.25"])
    share = np.mean([excursion_target(half, e) is not None for e in range(2000)])
    assert 0.22 < share < 0.28


def _run(tmp_path: Path, name: str, extra: list[str]) -> Path:
    cfg = load_run_config(None, [*TINY_TRAIN, "train.episodes=8", *extra])
    return train(cfg, tmp_path / name, progress=False)


def test_excursion_chunks_fly_to_their_point_and_train_deterministically(tmp_path: Path) -> None:
    import torch

    run = _run(tmp_path, "all", ["train.excursion_share=1.0"])
    cfg = load_run_config(None, [*TINY_TRAIN, "train.episodes=8", "train.excursion_share=1.0"])
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    replay = EpisodeReplay(cfg.train.optim.replay_episodes)
    replay.load_state_dict(state["replay"])
    half = np.asarray(cfg.scenario.area.half_extent)
    center = np.asarray(cfg.scenario.area.center)
    obs = replay.sample(len(replay), np.random.default_rng(0)).obs_BND.numpy()
    q_BN2 = obs[:, :, 1:3] * half + center
    # every recorded episode moved toward one of the drawn points in its first slots
    targets = np.array([excursion_target(cfg, e) for e in range(8)])
    step = cfg.scenario.flight.step_m
    closer = [
        np.any(np.linalg.norm(targets - q[0], axis=1) - np.linalg.norm(targets - q[1], axis=1) > 0.99 * step)
        for q in q_BN2
    ]
    assert all(closer)
    hashes = {
        json.loads((d / "metrics.json").read_text())["training"]["parameter_hash"]
        for d in (run, _run(tmp_path, "again", ["train.excursion_share=1.0"]))
    }
    assert len(hashes) == 1
    plain = json.loads((_run(tmp_path, "plain", []) / "metrics.json").read_text())["training"]["parameter_hash"]
    assert plain not in hashes


@pytest.mark.parametrize(
    "over, message",
    [
        (["train.excursion_share=1.5"], r"train.explore.excursion_share: must lie in \[0, 1\], got 1.5"),
        (
            ["train.excursion_share=0.2", "train.team.heading=reference_follower"],
            "replaces a learned heading's episodes; the team's heading is reference_follower",
        ),
        (["train.excursion_share=0.2", "train.collector=aec"], "set train.loop.collector=batched"),
    ],
)
def test_bad_excursion_settings_are_one_line_errors(over: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_run_config(None, over)
