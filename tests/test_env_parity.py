"""Parity: the AEC env (Discrete and box actions), the parallel env, the joint env and the
batched simulator (B > 1, the episode seeds) give identical positions, rates, successes and
rewards for the same seeds and the same scripted actions."""

from __future__ import annotations

import numpy as np
import pytest

import marl_uav
from marl_uav.config import load_scenario
from marl_uav.sim import World, advance, decide, reset
from marl_uav.sim.offload import top_u

SEEDS = (11, 12, 13)


@pytest.fixture(params=[["gds.count=5", "offload.max_offload=2"], ["timing.n_sync=5", "timing.n_local=2"]])
def cfg(request):
    return load_scenario(None, ["data.table=synthetic", "data.synthetic_samples=200", *request.param])


def script(cfg, seed: int):
    """Per slot: heading value a in [-1, 1] (float32; the box views' action, theta = pi * a), router
    scores (K float32), ratio index per GD."""
    rng = np.random.default_rng(1000 + seed)
    n, k, w = cfg.flight.num_slots, cfg.num_gds, cfg.num_ratios
    a = rng.uniform(-1, 1, n).astype(np.float32)
    a[::7] = np.float32(1.0)  # the bound itself is a valid heading
    a[3::7] = np.float32(-1.0)
    return a, rng.random((n, k)).astype(np.float32), rng.integers(0, w, (n, k))


def heading(a) -> np.ndarray:
    """theta = pi * a in float64, the radian action of the Discrete views (what the box views compute)."""
    return np.pi * np.asarray(a, dtype=np.float64)


def box_expert(i, w):
    """The centre of ratio bin i among w equal bins of [-1, 1]."""
    return np.float32(2 * (i + 0.5) / w - 1)


def record(info, reward):
    return (
        info["uav_xy"].copy(),
        info["rate_bps"].copy(),
        info["upload_ok"].copy(),
        info["correct"].copy(),
        info["offloaded"].copy(),
        reward,
    )


def run_aec(cfg, seed, box):
    theta, scores, idx = script(cfg, seed)
    w = cfg.num_ratios
    env = marl_uav.env(scenario=cfg, box_actions=box)
    env.reset(seed=seed)
    out = []
    for agent in env.agent_iter():
        _, _, term, _, _ = env.last()
        if term:
            env.step(None)
            continue
        n = env.unwrapped.sim_state.slot
        if agent == "uav":
            env.step(theta[n : n + 1] if box else heading(theta[n : n + 1]))
            out.append(record(env.unwrapped.infos["uav"], env.unwrapped.rewards["uav"]))
        elif agent == "router":
            env.step(scores[n])
        else:
            k = int(agent.split("_")[1])
            env.step(np.array([box_expert(idx[n, k], w)], dtype=np.float32) if box else int(idx[n, k]))
    return out, env.unwrapped.sim_state.traj_BN2[0].copy()


def run_parallel(cfg, seed, box=False, due_only=False):
    theta, scores, idx = script(cfg, seed)
    w = cfg.num_ratios
    env = marl_uav.parallel_env(scenario=cfg, box_actions=box, due_only=due_only)
    env.reset(seed=seed)
    out, n = [], 0

    def actions(n):
        out = {"uav": theta[n : n + 1] if box else heading(theta[n : n + 1]), "router": scores[n]}
        out.update(
            {f"expert_{k}": np.array([box_expert(idx[n, k], w)]) if box else int(idx[n, k]) for k in range(cfg.num_gds)}
        )
        return out

    while env.agents:
        _, rew, _, _, infos = env.step(actions(n))
        if "uav" not in rew:  # due_only entered a decision slot: the router's step returns the uav's r[n]
            _, rew, _, _, infos = env.step(actions(n + 1))
        out.append(record(infos["uav"], rew["uav"]))
        n += 1
    return out, env.sim_state.traj_BN2[0].copy()


def run_joint(cfg, seed):
    theta, scores, idx = script(cfg, seed)
    env = marl_uav.joint_env(scenario=cfg)
    env.reset(seed=seed)
    w = cfg.num_ratios
    out = []
    for n in range(cfg.flight.num_slots):
        a = np.concatenate([theta[n : n + 1], scores[n], box_expert(idx[n], w).astype(np.float32)])
        _, r, _, _, info = env.step(a)
        out.append(record(info, r))
    return out, env.unwrapped.sim_state.traj_BN2[0].copy()


def run_batched(cfg):
    world = World.build(cfg)
    scripts = [script(cfg, s) for s in SEEDS]
    st = reset(world, list(SEEDS))
    per_slot = []
    for n in range(cfg.flight.num_slots):
        if world.schedule.is_decision(n):
            scores = np.stack([sc[1][n] for sc in scripts]).astype(np.float64)
            idx = np.stack([sc[2][n] for sc in scripts])
            decide(world, st, top_u(scores, cfg.offload.max_offload), idx)
        theta = heading([sc[0][n] for sc in scripts])
        per_slot.append(advance(world, st, theta))
    return per_slot, st.traj_BN2


def test_all_views_agree_bit_for_bit(cfg) -> None:
    per_slot, traj_batched = run_batched(cfg)
    for b, seed in enumerate(SEEDS):
        views = {
            "aec": run_aec(cfg, seed, box=False),
            "aec_box": run_aec(cfg, seed, box=True),
            "parallel": run_parallel(cfg, seed),
            "parallel_box": run_parallel(cfg, seed, box=True),
            "parallel_due_only": run_parallel(cfg, seed, due_only=True),
            "joint": run_joint(cfg, seed),
        }
        for name, (rows, traj) in views.items():
            assert np.array_equal(traj, traj_batched[b]), name
            assert len(rows) == len(per_slot)
            for n, (row, res) in enumerate(zip(rows, per_slot)):
                xy, rate, ok, correct, off, reward = row
                assert np.array_equal(xy, traj_batched[b, n]), (name, n)
                assert np.array_equal(rate, res.rate_BK[b]), (name, n)
                assert np.array_equal(ok, res.upload_ok_BK[b]), (name, n)
                assert np.array_equal(correct, res.correct_BK[b]), (name, n)
                assert np.array_equal(off, res.offloaded_BK[b]), (name, n)
                assert reward == float(res.reward_B[b]), (name, n)
    # the script exercises uploads: some succeed, some fail
    ok_any = np.stack([r.upload_ok_BK for r in per_slot])
    off_any = np.stack([r.offloaded_BK for r in per_slot])
    assert ok_any.any() and (off_any & ~ok_any).any()


@pytest.mark.parametrize(
    ("sizes", "periods"), [((500, 500, 500, 500), 12), ((7, 3, 1000, 2**20), 13), ((5,), 9), ((1, 4), 3)]
)
def test_batched_reset_draws_what_each_episode_stream_draws(sizes, periods) -> None:
    """The batched core's reset replays Generator.integers on raw draws (speed at large B); the
    numbers must be those of each episode's own `data` stream."""
    from marl_uav.sim.data import draw_samples, fill_samples_batch

    rng = np.random.default_rng(0)
    pools = [rng.permutation(2**21)[:n] for n in sizes]
    seeds = list(range(2000)) + [2**40 + 7, 123456789]
    out = np.empty((len(seeds), periods, len(pools)), dtype=np.int64)
    fill_samples_batch(pools, periods, seeds, out)
    ref = np.stack([draw_samples(pools, periods, s) for s in seeds])
    assert np.array_equal(out, ref)


def test_vectorised_stream_seeding_matches_numpy() -> None:
    """rng.raw_draws seeds all episodes' PCG64 streams at once; same raw outputs as numpy's own."""
    from marl_uav.sim.rng import raw_draws, seed_sequence

    seeds = list(range(500)) + [2**32 - 1, 2**32, 2**40 + 7, 2**63, 2**64 - 1, 2**64 + 5]
    got = raw_draws(seeds, "data", 9)
    ref = np.stack([np.random.PCG64(seed_sequence(s, "data")).random_raw(9) for s in seeds])
    assert got.dtype == np.uint64 and np.array_equal(got, ref)
    with pytest.raises(ValueError, match="non-negative integer"):
        raw_draws([3, -1], "data", 2)
