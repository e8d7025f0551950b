"""The per-GD factorised critic (`train.critic_arch = factorised`, issue 21 item 1): one per-GD
term shared by all GDs (Q invariant under a joint permutation of the GDs), an exact subset argmax
(top-U of the marginal values = brute force over every U-subset), the per-period evaluation
matching a per-slot one, the flat option untouched, a deterministic tiny training run."""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from marl_uav.hdrl import paths
from marl_uav.hdrl.critics import Critics
from marl_uav.hdrl.factorised_critic import GD_FEATURES, FactorisedCritic, GDGeometry
from marl_uav.hdrl.qvalues import FactorisedQ, _head_RH
from marl_uav.hdrl.relax import hard_top_k
from marl_uav.schema import ConfigError
from marl_uav.training.build import build_learner, build_world
from marl_uav.training.collector import Exploration
from marl_uav.training.config import RunConfig, load_run_config
from marl_uav.training.diagnostics import DiagnosticStates, _row_corr, diagnose, rank_corr_ceiling
from marl_uav.training.trainer import train

from .conftest import TINY_RUN_SCENARIO

EXPL = Exploration(0.5, 0.5, 0.1)
FACT = "train.critic_arch=factorised"


def _cfg(*extra: str) -> RunConfig:
    return load_run_config(None, [*TINY_RUN_SCENARIO, FACT, *extra])


def _critic(seed: int = 0, w: int = 4, ctx: int = 7, cobs: int = 11, h: int = 2) -> FactorisedCritic:
    torch.manual_seed(seed)
    return FactorisedCritic(cobs, ctx, w, hidden=16, gd_hidden=8, heading_dim=h)


def _inputs(r: int, k: int, w: int = 4, seed: int = 1) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    cobs = torch.randn(r, 11, generator=g)
    ctx = torch.randn(r, 7, generator=g)
    head = torch.randn(r, 2, generator=g)
    gd = torch.randn(r, k, GD_FEATURES, generator=g)
    zx = torch.rand(r, k, generator=g)
    zom = torch.softmax(torch.randn(r, k, w, generator=g), dim=-1)
    return cobs, ctx, head, gd, zx, zom


def test_q_is_invariant_under_a_joint_permutation_of_the_gds() -> None:
    critic = _critic()
    cobs, ctx, head, gd, zx, zom = _inputs(5, 6)
    q = critic.state_value(cobs, head) + critic.gd_terms(ctx, head, gd, zx, zom).sum(-1)
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    terms_p = critic.gd_terms(ctx, head, gd[:, perm], zx[:, perm], zom[:, perm])
    q_p = critic.state_value(cobs, head) + terms_p.sum(-1)
    torch.testing.assert_close(q_p, q, rtol=1e-6, atol=1e-6)
    # …and the per-GD terms themselves are permuted, not merely their sum: one g for all GDs
    torch.testing.assert_close(terms_p, critic.gd_terms(ctx, head, gd, zx, zom)[:, perm])
    # a GD's term depends on its own features: changing GD 0's changes only term 0
    gd2 = gd.clone()
    gd2[:, 0] += 1.0
    diff = (critic.gd_terms(ctx, head, gd2, zx, zom) - critic.gd_terms(ctx, head, gd, zx, zom)).abs()
    assert diff[:, 0].min() > 0 and diff[:, 1:].max() == 0


@pytest.mark.parametrize(("k", "u", "masked"), [(4, 2, True), (6, 3, True), (7, 2, False), (5, 4, True), (12, 6, True)])
def test_top_u_of_the_marginal_values_is_the_brute_force_argmax_over_every_subset(k: int, u: int, masked: bool) -> None:
    critic = _critic(seed=k)
    cobs, ctx, head, gd, _, zom = _inputs(9, k, seed=k + 10)
    subsets = torch.tensor([[1.0 if j in c else 0.0 for j in range(k)] for c in itertools.combinations(range(k), u)])
    # brute force: the full Q of every subset from gd_terms directly (not via marginal values)
    q_all = []
    for s in subsets:
        s_RK = s.expand(9, k)
        om = zom * s_RK.unsqueeze(-1) if masked else zom
        q_all.append(critic.state_value(cobs, head) + critic.gd_terms(ctx, head, gd, s_RK, om).sum(-1))
    q_CR = torch.stack(q_all)
    best = subsets[q_CR.argmax(dim=0)]
    m = critic.marginal_values(ctx, head, gd, zom, masked=masked)
    fast = hard_top_k(m, u)
    pick = (fast.unsqueeze(0) == subsets.unsqueeze(1)).all(dim=-1).float().argmax(dim=0)  # (R,) its index
    # its Q is the maximum over all C(K, U) subsets (up to float rounding of near-ties) …
    torch.testing.assert_close(q_CR[pick, torch.arange(9)], q_CR.max(dim=0).values, rtol=0, atol=1e-6)
    # … and where the U-th and (U+1)-th marginal values are apart, it is the same subset
    ms = m.sort(dim=-1, descending=True).values
    clear = (ms[:, u - 1] - ms[:, u] > 1e-4) if u < k else torch.ones(9, dtype=torch.bool)
    assert clear.sum() >= 3
    torch.testing.assert_close(fast[clear], best[clear])
    scored = critic.score_subsets(cobs, ctx, head, gd, zom, subsets.unsqueeze(1).expand(-1, 9, -1), masked=masked)
    torch.testing.assert_close(scored, q_CR, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("masked", [True, False])
def test_marginal_values_equal_the_two_term_spelling(masked: bool) -> None:
    """m_k = g(·, 1, ẑ_ω) − g(·, 0, 0 or ẑ_ω): the shared-first-layer spelling agrees with two
    `gd_terms` calls to float rounding."""
    critic = _critic(seed=3)
    _, ctx, head, gd, _, zom = _inputs(33, 9, seed=4)
    ones, zeros = torch.ones(33, 9), torch.zeros(33, 9)
    want = critic.gd_terms(ctx, head, gd, ones, zom) - critic.gd_terms(
        ctx, head, gd, zeros, torch.zeros_like(zom) if masked else zom
    )
    got = critic.marginal_values(ctx, head, gd, zom, masked=masked)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("outlook", [False, True])
def test_gd_geometry_features_equal_the_concatenated_spelling(outlook: bool) -> None:
    """`features` writes float32 directly; bit for bit the float64 concatenation it replaced."""
    from marl_uav.sim.channel import rates

    world = build_world(_cfg())
    k = world.num_gds
    geo = GDGeometry.of(world)
    if outlook:
        geo = dataclasses.replace(geo, outlook_col=3 + 4 * k)
    obs = torch.rand(6, 3 + (6 if outlook else 1) * k, generator=torch.Generator().manual_seed(2)) * 2 - 1
    o = obs.numpy()
    q = o[:, 1:3].astype(np.float64) * geo.half_2 + geo.center_2
    parts = [
        o[:, 3 : 3 + k, None],
        (geo.gd_xy_K2[None] - q[:, None, :]) / geo.half_2,
        (rates(q, geo.gd_xy_K2, geo.altitude_m, geo.channel) / geo.max_rate)[:, :, None],
    ]
    if outlook:
        parts.append(o[:, 3 + 4 * k : 3 + 6 * k].reshape(-1, 2, k).transpose(0, 2, 1))
    want = np.concatenate(parts, axis=2).astype(np.float32)
    got = geo.features(obs)
    assert got.shape == (6, k, geo.feature_width)
    np.testing.assert_array_equal(got.numpy(), want)


def test_gd_geometry_features_permute_with_the_gds() -> None:
    cfg = _cfg()
    world = build_world(cfg)
    geo = GDGeometry.of(world)
    k = world.num_gds
    obs = torch.rand(4, 3 + k)
    f = geo.features(obs)
    assert f.shape == (4, k, GD_FEATURES) and f.dtype == torch.float32
    torch.testing.assert_close(f[:, :, 0], obs[:, 3 : 3 + k])
    assert torch.all(f[:, :, 3] > 0) and torch.all(f[:, :, 3] <= 1.0 + 1e-6)  # rate / r_max
    perm = np.array([2, 0, 1])[:k]
    geo_p = dataclasses.replace(geo, gd_xy_K2=geo.gd_xy_K2[perm])
    obs_p = torch.cat([obs[:, :3], obs[:, 3:][:, perm]], dim=1)
    torch.testing.assert_close(geo_p.features(obs_p), f[:, perm])


def test_per_period_q_equals_the_per_slot_spelling() -> None:
    from .test_train_update import _batch

    cfg = _cfg()
    learner, _ = build_learner(cfg)
    batch = _batch(cfg)
    critic = learner.critics
    assert isinstance(critic, FactorisedCritic)
    s_ = paths.update_inputs(learner.ctx, batch, 0.05, 0.25)
    cobs = s_.cobs_BNC
    ix = learner.ctx.index
    b, n = batch.theta_BN.shape
    q = learner.nets.q.q(learner.ctx, s_, cobs, batch.theta_BN, batch.zxi_BPK, batch.zom_BPKW, batch.xi_BPK).view(b, n)
    head_RH = functools.partial(_head_RH, learner.ctx)
    with torch.no_grad():
        for i in range(b):
            for s in range(n):
                head = head_RH(batch.theta_BN[i, s : s + 1])
                want = critic.state_value(cobs[i, s : s + 1], head)
                if ix.active_N[s] > 0:
                    j = int(ix.period_N[s])
                    d = int(ix.decision_P[j])
                    hd = head_RH(batch.theta_BN[i, d : d + 1])
                    ctx = learner.ctx.split.context(cobs[i, d : d + 1])
                    om = (batch.zom_BPKW[i, j] * batch.xi_BPK[i, j].unsqueeze(-1)).unsqueeze(0)
                    gd_s = learner.ctx.gd_geometry.features(batch.obs_BND[i, d : d + 1])  # type: ignore[union-attr]
                    want = want + critic.gd_terms(ctx, hd, gd_s, batch.zxi_BPK[i, j : j + 1], om).sum(-1)
                torch.testing.assert_close(q[i, s : s + 1].detach(), want, rtol=1e-5, atol=1e-5)


def test_factorised_gating_step_pulls_toward_the_top_u_of_the_marginal_values(monkeypatch: pytest.MonkeyPatch) -> None:
    from .test_train_update import _batch

    cfg = _cfg()
    learner, world = build_learner(cfg)
    batch = _batch(cfg)
    k, p = world.num_gds, learner.ctx.index.num_periods
    value = torch.tensor([0.0, 3.0, 1.0])  # best {1, 2} at U = 2
    monkeypatch.setattr(learner.critics, "marginal_values", lambda ctx, head, gd, om, masked: value.expand(len(ctx), k))
    zx = torch.zeros(3, p, k, requires_grad=True)
    zo = torch.zeros(3 * p, k, learner.ctx.w)
    loss = paths.gating_loss(
        learner.ctx, paths.update_inputs(learner.ctx, batch, 0.05, 0.25), learner.nets, zx, zo, EXPL
    )
    loss.backward()
    g = zx.grad.reshape(-1, k)[learner.ctx.index.has_decision_P.repeat(3)].mean(dim=0)  # type: ignore[union-attr]
    assert g[1] < 0 and g[2] < 0 and g[0] > 0
    # every decision state is scored (no gating_rows cap): each row carries gradient
    rows = zx.grad.reshape(-1, k)[learner.ctx.index.has_decision_P.repeat(3)]  # type: ignore[union-attr]
    assert torch.all(rows.abs().sum(dim=1) > 0)


def test_flat_is_the_default_and_builds_todays_critic() -> None:
    cfg = load_run_config(None, TINY_RUN_SCENARIO)
    assert cfg.train.nets.critic_arch == "flat"
    learner, _ = build_learner(cfg)
    assert (
        isinstance(learner.critics, Critics)
        and not isinstance(learner.nets.q, FactorisedQ)
        and learner.ctx.gd_geometry is None
    )
    assert isinstance(build_learner(_cfg())[0].critics, FactorisedCritic)


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        (["train.team.critics=decentralised"], "train.nets.critic_arch"),
        (["train.critic_input=state"], "train.nets.critic_arch"),
        (["train.critic_gd_hidden=0"], "train.nets.critic_gd_hidden"),
        (["train.critic_arch=deep"], "critic_arch"),
    ],
)
def test_bad_factorised_settings_are_config_errors(extra: list[str], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        _cfg(*extra)


def test_diagnostics_score_the_factorised_critic() -> None:
    cfg = _cfg()
    learner, world = build_learner(cfg)
    states = DiagnosticStates.build(world, learner, seed=0, episodes=4, critic_state=False)
    d = diagnose(learner, states, EXPL, 0.5)
    assert -1.0 <= d["critic_rank_corr"] <= 1.0
    # the ceiling is greedy-entropy's own score's correlation with the gains on the same states
    ceiling = rank_corr_ceiling(states)
    score = states.entropy_DK @ states.candidates_CK.numpy().T
    assert ceiling == pytest.approx(_row_corr(score, states.gain_DC)) and -1.0 <= ceiling <= 1.0
    # a critic that scores exactly the gains reaches 1, above the noisy entropy score
    assert _row_corr(states.gain_DC, states.gain_DC) == pytest.approx(1.0)
    assert ceiling < 1.0


TINY_TRAIN = [
    "train.episodes=8",
    "train.warmup_episodes=2",
    "train.batch_episodes=2",
    "train.replay_episodes=5",
    "train.checkpoint_every=0",
    "train.tensorboard=false",
    "train.diagnostics_every=4",
]


def _metrics(run: Path) -> dict[str, object]:
    return json.loads((run / "metrics.json").read_text())["training"]  # type: ignore[no-any-return]


@pytest.mark.slow
@pytest.mark.parametrize(
    "team", [[], ["train.team.inference_net=monolithic"], ["train.team.heading=reference_follower"]]
)
def test_factorised_training_is_deterministic_finite_and_differs_from_flat(tmp_path: Path, team: list[str]) -> None:
    cfg = _cfg(*TINY_TRAIN, *team)
    a = _metrics(train(cfg, tmp_path / "a", progress=False))
    b = _metrics(train(cfg, tmp_path / "b", progress=False))
    assert a["parameter_hash"] == b["parameter_hash"] and a["updates"] == 7
    flat = load_run_config(None, [*TINY_RUN_SCENARIO, *TINY_TRAIN, *team])
    assert _metrics(train(flat, tmp_path / "flat", progress=False))["parameter_hash"] != a["parameter_hash"]
    rows = (tmp_path / "a" / "log.csv").read_text().splitlines()
    head = rows[0].split(",")
    last = dict(zip(head, rows[-1].split(",")))
    assert np.isfinite(float(last["critic_loss"])) and np.isfinite(float(last["actor_loss"]))


@pytest.mark.parametrize("path", ["paper", "ours"])
def test_target_q_equals_the_per_slot_spelling(path: str) -> None:
    """At a bootstrap slot j the target Q' is V'(c[j], θ'[j]) plus, once j's period has decided,
    the per-GD terms at the period's decision slot with the heading there: the target UAV
    actor's where j is that decision slot, the stored one after it (the paper's one-step
    targets exercise both; ours bootstrap at period starts, before their decisions: V' only)."""
    from .test_train_update import _batch

    cfg = _cfg(f"train.update_path={path}")
    learner, _ = build_learner(cfg)
    batch = _batch(cfg)
    ix = learner.ctx.index
    s_ = paths.update_inputs(learner.ctx, batch, 0.05, 0.25)
    cobs = s_.cobs_BNC
    js = torch.from_numpy(ix.boot_slots).long()
    b, nj = batch.theta_BN.shape[0], len(js)
    head_RH = functools.partial(_head_RH, learner.ctx)
    with torch.no_grad():
        assert learner.nets.target_uav is not None
        th1 = learner.nets.target_uav(batch.uav_obs_BNU[:, js].reshape(b * nj, -1))
        zx, zo, xi = learner.ctx.path.target_decision(learner.ctx, batch, learner.nets.target_inference, js, EXPL)
        got = learner.nets.q.target_q(learner.ctx, s_, js, th1, zx, zo, xi).view(b, nj)
        critic = learner.nets.q.target_critics
        assert isinstance(critic, FactorisedCritic) and learner.ctx.gd_geometry is not None
        th1_BJ = th1.view(b, nj)
        for i in range(b):
            for c, j in enumerate(js.tolist()):
                want = critic.state_value(cobs[i, j : j + 1], head_RH(th1_BJ[i, c : c + 1]))
                if ix.active_N[j] > 0:
                    d = int(ix.decision_P[ix.period_N[j]])
                    th_d = th1_BJ[i, c : c + 1] if d == j else batch.theta_BN[i, d : d + 1]
                    om = (zo[i, c] * xi[i, c].unsqueeze(-1)).unsqueeze(0)
                    gd = learner.ctx.gd_geometry.features(batch.obs_BND[i, d : d + 1])
                    ctx = learner.ctx.split.context(cobs[i, d : d + 1])
                    terms = critic.gd_terms(ctx, head_RH(th_d), gd, zx[i, c : c + 1], om)
                    want = want + terms.sum(-1)
                torch.testing.assert_close(got[i, c : c + 1], want, rtol=1e-5, atol=1e-5)
    if path == "paper":  # both branches were taken
        assert bool(ix.is_decision_N[js].any()) and bool((ix.active_N[js] * (~ix.is_decision_N[js]).float()).any())
    else:
        assert not bool(ix.active_N[js].any())


@pytest.mark.parametrize("router_update", ["actor_and_gating", "gating"])
def test_router_update_gating_leaves_the_router_to_the_gating_step(
    router_update: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`train.router_update = gating`: the actor loss no longer reaches the router (only the
    gating step does), the experts still learn from it; the default keeps both."""
    from .test_train_update import _batch

    eq = ["train.actor_arch=equivariant", "scenario.observation.extra_features=true"]
    cfg = _cfg(*eq, f"train.router_update={router_update}")
    learner, _ = build_learner(cfg)
    batch = _batch(cfg)
    # a gating step that carries no gradient: what moves the router is then the actor loss alone
    monkeypatch.setattr(paths, "gating_loss", lambda ctx, s, nets, zx, zo, expl: 0.0 * zx.sum())
    inference = learner.policy.inference
    assert inference is not None
    before = {n: p.detach().clone() for n, p in inference.named_parameters()}
    learner.update(batch, 0.05, EXPL)
    moved = {n: not torch.equal(before[n], p) for n, p in inference.named_parameters()}
    router = [m for n, m in moved.items() if n.startswith("router.")]
    experts = [m for n, m in moved.items() if n.startswith("expert.")]
    assert router and experts and all(experts)
    assert all(router) if router_update == "actor_and_gating" else not any(router)


def test_router_update_gating_needs_the_gating_step() -> None:
    assert _cfg().train.update.router_update == "actor_and_gating"
    with pytest.raises(ConfigError, match="train.update.router_update"):
        _cfg("train.router_update=gating", "train.gating_step=0")
    with pytest.raises(ConfigError, match="train.update.router_update"):
        _cfg("train.router_update=gating", "train.update_path=paper")
    with pytest.raises(ConfigError, match="train.update.router_update"):
        _cfg("train.router_update=gating", "train.team.router=greedy_entropy")
