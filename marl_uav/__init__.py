"""marl_uav: UAV-assisted cooperative edge inference as a PettingZoo environment, and HDRL-MoE.

`marl_uav.env()` / `marl_uav.raw_env` (AEC), `marl_uav.parallel_env()` (one step per slot) and
`marl_uav.joint_env()` (Gymnasium, one centralised controller) and `marl_uav.torchrl_env()`
(TorchRL, B episodes in lockstep; needs the `ecosystem` extra) are views of one simulator,
`marl_uav.sim`. `marl_uav.single_agent_env(agent=…, others=…)` is a Gymnasium env in which one
agent learns and the rest act by given parts, and `marl_uav.single_agent_vec_env(…, num_envs=B)`
the same for B episodes in lockstep as one native SB3 `VecEnv` (needs the `ecosystem` extra).
`import marl_uav` registers the ids `marl_uav/CoInference-v0` (PettingZoo, AEC and parallel),
`marl_uav/CoInferenceJoint-v0` and the one-part views `marl_uav/Router-v0`,
`marl_uav/Experts-v0`, `marl_uav/UAV-v0` (Gymnasium): it imports PettingZoo's and Gymnasium's
registries (~0.3 s), never torch or matplotlib; the envs themselves load lazily.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

__all__ = [
    "env",
    "raw_env",
    "parallel_env",
    "joint_env",
    "torchrl_env",
    "single_agent_env",
    "single_agent_vec_env",
    "allowed_parts",
    "allow_parts",
    "__version__",
]


def __getattr__(name: str) -> Any:
    # Lazy: the env modules (and the sim, numpy-heavy) load on first use.
    if name in ("env", "raw_env", "parallel_env", "joint_env"):
        from marl_uav.envs import coinference

        return getattr(coinference, name)
    if name == "torchrl_env":
        from marl_uav.envs.torchrl_batched import CoInferenceTorchRLEnv

        return CoInferenceTorchRLEnv
    if name in ("allowed_parts", "allow_parts"):
        from agents import trust

        return getattr(trust, name)
    raise AttributeError(f"module 'marl_uav' has no attribute {name!r}")


def single_agent_env(agent: str = "router", others: Any = None, *, allow_parts: Any = None, **kwargs: Any) -> Any:
    """A Gymnasium env where `agent` (`router`, `experts` or `uav`) learns and the rest act by
    `others`: a `ComposedTeam`, a run directory (its deterministic team) or None (GI's parts).
    See `agents.single_agent` (its env card); `kwargs` are the scenario arguments of the envs.
    `allow_parts`: the user parts (modules or `pkg.mod:Class`) a run directory's config may
    import; a run directory alone imports none (`agents.trust`)."""
    from agents.single_agent import SingleAgentEnv

    others, kwargs = _others(others, kwargs, allow_parts)
    return SingleAgentEnv(agent, others, **kwargs)


def single_agent_vec_env(
    agent: str = "router", others: Any = None, num_envs: int = 16, *, allow_parts: Any = None, **kwargs: Any
) -> Any:
    """`single_agent_env(agent, others, **kwargs)` for `num_envs` episodes in lockstep, as one
    native Stable-Baselines3 `VecEnv` over the batched sim (`PPO("MlpPolicy", venv, seed=0)`
    works). See `agents.single_agent_vec` (its env card)."""
    from agents.single_agent_vec import SingleAgentVecEnv

    others, kwargs = _others(others, kwargs, allow_parts)
    return SingleAgentVecEnv(agent, others, num_envs=num_envs, **kwargs)


def _others(others: Any, kwargs: dict[str, Any], allow_parts: Any = None) -> tuple[Any, dict[str, Any]]:
    """A run directory as the others: its deterministic team, and its scenario unless one is given."""
    from pathlib import Path

    if isinstance(others, (str, Path)):
        from marl_uav.runs.evaluate import load_policy

        cfg, others = load_policy(others, allow_parts=allow_parts)
        if not kwargs.get("scenario") and not kwargs.get("config_path") and not kwargs.get("overrides"):
            kwargs = {**kwargs, "scenario": cfg.scenario}  # the run's own scenario unless one is given
    return others, kwargs


def _register() -> None:
    from marl_uav.envs import register_envs

    register_envs()


_register()
