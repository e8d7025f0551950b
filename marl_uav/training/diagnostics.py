"""Learning diagnostics: is the critic learning the value of a selection, and is the gating
following it? Cheap enough to run every few dozen episodes of every run.

A fixed set of decision states is rolled out once per run, on the training split, by a fixed
behaviour (the reference follower, the greedy-entropy router, max-feasible ratios), so
the states do not move with the policy. At each state every candidate U-subset S (all C(K, U)
when there are few, else random ones) has a *realised gain*: Σ_{k∈S} (the reward's loss of k's
local answer − that of its UAV answer at the smallest ratio; the loss is the CE, or the error
or expected error with `reward.inference = errors | expected_errors`), 0 for a GD whose upload
would not fit along the reference path. It uses the labels; it is a diagnostic, never a training signal.

* `critic_rank_corr` — mean over states of the Pearson correlation between the critic's
  Q(o, ã_S) and the realised gains of the candidates: ≈ 0 the critic cannot tell selections
  apart, → 1 it ranks them as the data does. Each selected GD is scored at the smallest upload
  ratio, or at ratio 0 where masked experts (`train.expert_mask=outlook`) may not take it
  (`probe_ratios`): a critic is asked only about actions its policy can take.
* `gating_greedy_agreement` — |top-U(z_ξ) ∩ top-U(entropies)| / U over the states: how often the
  learned router picks what greedy-entropy (near-optimal on the shipped scenario) picks.
* `gating_logit_spread` — mean of max − min of z_ξ (a collapsed router shows a large spread that
  does not follow the entropies).

`rank_corr_ceiling` gives `critic_rank_corr`'s reference on the same states: greedy-entropy's own
score's correlation with the (noisy) realised gains; with `channel=True`, the channel-aware
heuristic's — the entropies of the GDs whose upload fits along the reference path (what
`bayes_foresight` knows beside the entropies), which is the higher reference where the channel
binds (the trade-off scenario).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from agents.equivariant import EquivariantMoE, feasible_ratios
from agents.heuristics import ReferenceFollower, trajectory_capacity
from agents.learned import ExplorationNoise
from agents.team import build_team
from agents.team_spec import TeamSpec
from marl_uav.hdrl.critics import candidate_sets
from marl_uav.hdrl.learner import Learner
from marl_uav.hdrl.replay import ReplayBatch
from marl_uav.sim.core import advance, reset
from marl_uav.sim.feasibility import episode_shadowing
from marl_uav.sim.rng import child_seeds, stream
from marl_uav.sim.world import World
from marl_uav.training.collector import Exploration, collect_batched

DIAGNOSTIC_KEYS = ("critic_rank_corr", "gating_greedy_agreement", "gating_logit_spread")


@dataclass(frozen=True, eq=False)
class DiagnosticStates:
    """D decision states: what the critic and the inference actor see there, and the realised
    gain of each candidate subset."""

    episodes: ReplayBatch
    """The rolled-out episodes the critic's inputs are built from."""
    decision_slots: torch.Tensor
    obs_DO: torch.Tensor
    theta_D: torch.Tensor
    entropy_DK: np.ndarray
    candidates_CK: torch.Tensor
    gain_DC: np.ndarray
    fits_DK: np.ndarray
    """Whether GD k's smallest upload fits along the reference follower's flight at each state."""

    @classmethod
    def build(
        cls, world: World, learner: Learner, *, seed: int, episodes: int = 32, critic_state: bool
    ) -> DiagnosticStates:
        seeds = child_seeds(seed, "diagnostics", episodes)
        behaviour = build_team(TeamSpec(heading="reference_follower", router="greedy_entropy", experts="max_feasible"))
        batch, _ = collect_batched(
            world,
            behaviour,
            seeds,
            Exploration(1.0, 1.0, 0.0),
            ExplorationNoise(stream(seed, "diagnostics")),
            critic_state=critic_state,
        )
        ix = learner.ctx.index
        t = ReplayBatch(**{name: torch.from_numpy(a) for name, a in batch.arrays().items()})
        valid = ix.has_decision_P.numpy()
        dec = ix.decision_P.numpy()[valid]
        b = len(seeds)
        st = reset(world, seeds)
        samples = st.samples_BPK[:, valid]  # (B, P', K)
        loss = world.loss_SO  # the reward's loss (`reward.inference`), what the critic is trained on
        w1 = 1 if len(world.ratios_W) > 1 else 0
        fits = (
            trajectory_capacity(world, batch_traj(world, seeds), episode_shadowing(world, seeds))[:, valid]
            >= world.ratios_W[w1] * world.cfg.offload.payload_bits
        )
        gain_BPK = np.where(fits, loss[samples, 0] - loss[samples, w1], 0.0)
        k, u = world.num_gds, world.cfg.offload.max_offload
        cand = candidate_sets(k, u, 64)
        if cand is None:
            rng = stream(seed, "diagnostics_candidates")
            rows = np.zeros((64, k), dtype=np.float32)
            for i in range(64):
                rows[i, rng.choice(k, size=u, replace=False)] = 1.0
            cand = torch.from_numpy(rows)
        gain = gain_BPK.reshape(-1, k) @ cand.numpy().T.astype(np.float64)
        return cls(
            episodes=t,
            decision_slots=torch.from_numpy(dec).long(),
            obs_DO=t.obs_BND[:, dec].reshape(b * len(dec), -1),
            theta_D=t.theta_BN[:, dec].reshape(-1),
            entropy_DK=world.outcomes.entropy_S[samples].reshape(-1, k),
            candidates_CK=cand,
            gain_DC=gain,
            fits_DK=fits.reshape(-1, k),
        )


def batch_traj(world: World, seeds: list[int]) -> np.ndarray:
    """The reference follower's trajectories for these episodes (the diagnostic behaviour's)."""
    st = reset(world, seeds)
    follower = ReferenceFollower()
    while st.slot < world.num_slots:
        advance(world, st, follower.heading(world, st, explore=False))
    return st.traj_BN2


def diagnose(learner: Learner, states: DiagnosticStates, expl: Exploration, progress: float) -> dict[str, float]:
    """The diagnostics of the learner's current critic and gating on the fixed states
    (`progress` = e / episodes, the critic's fingerprint when it has one)."""
    cand = states.candidates_CK
    k = cand.shape[1]
    d = states.obs_DO.shape[0]
    cobs = learner.critic_inputs(states.episodes, progress)[:, states.decision_slots].reshape(d, -1)
    with torch.no_grad():
        om = probe_ratios(learner, states.obs_DO, k)
        zx = None
        if learner.policy.inference is not None:
            zx, _ = learner.policy.inference(states.obs_DO)
        q = (
            learner.nets.q.score_subsets(learner.ctx, cobs, states.obs_DO, states.theta_D, om, cand)
            .T.numpy()
            .astype(np.float64)
        )
    corr = _row_corr(q, states.gain_DC)
    out = {"critic_rank_corr": corr, "gating_greedy_agreement": math.nan, "gating_logit_spread": math.nan}
    if zx is not None:
        u = int(cand[0].sum())
        z = zx.numpy()
        top_z = np.argsort(-z, axis=1, kind="stable")[:, :u]
        top_e = np.argsort(-states.entropy_DK, axis=1, kind="stable")[:, :u]
        overlap = [len(set(a_) & set(b_)) for a_, b_ in zip(top_z.tolist(), top_e.tolist())]
        out["gating_greedy_agreement"] = float(np.mean(overlap)) / u
        out["gating_logit_spread"] = float(np.mean(z.max(axis=1) - z.min(axis=1)))
    return out


def probe_ratios(learner: Learner, obs_DO: torch.Tensor, num_gds: int) -> torch.Tensor:
    """(D, K, W) the one-hot ratio each candidate's GDs are scored at: the smallest upload ratio
    (the realised gain's), except where the learned experts' mask (`train.expert_mask=outlook`)
    forbids it at that state — there ratio 0, the only action of that GD the critic was trained
    on (its value is then what the gain says: no upload gain). Without a mask, every GD at the
    smallest upload ratio."""
    w = learner.ctx.w
    w1 = 1 if w > 1 else 0
    om = torch.zeros((obs_DO.shape[0], num_gds, w))
    inference = learner.policy.inference
    fractions = inference.fractions_W if isinstance(inference, EquivariantMoE) else None
    if fractions is None:
        om[:, :, w1] = 1.0
        return om
    allowed = feasible_ratios(obs_DO, num_gds, fractions)[:, :, w1]
    om[:, :, w1] = allowed.float()
    om[:, :, 0] = (~allowed).float()
    return om


def rank_corr_ceiling(states: DiagnosticStates, *, channel: bool = False) -> float:
    """`critic_rank_corr`'s reference on the same states: the correlation of greedy-entropy's own
    score of each candidate, Σ_{k∈S} t_k, with the realised gains (with `channel`: Σ_{k∈S} t_k
    over the GDs whose upload fits, the channel-aware score). The gains are noisy labels (one
    sample per GD), so no scorer reaches 1; a critic is read beside the larger of the two."""
    t_DK = states.entropy_DK.astype(np.float64)
    if channel:
        t_DK = np.where(states.fits_DK, t_DK, 0.0)
    score_DC = t_DK @ states.candidates_CK.numpy().T.astype(np.float64)
    return _row_corr(score_DC, states.gain_DC)


def _row_corr(a_DC: np.ndarray, b_DC: np.ndarray) -> float:
    """Mean Pearson correlation of matching rows (rows where either side is constant are skipped)."""
    a = a_DC - a_DC.mean(axis=1, keepdims=True)
    b = b_DC - b_DC.mean(axis=1, keepdims=True)
    den = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    ok = den > 1e-12
    return float(np.mean((a * b).sum(axis=1)[ok] / den[ok])) if ok.any() else math.nan
