"""PettingZoo / Gymnasium views of the simulator: AEC (`coinference`), parallel, joint (Gymnasium).

Importing this package (and so `import marl_uav`) registers the versioned ids:

* `pettingzoo.make("aec", "marl_uav/CoInference-v0", **kw)` — the AEC env with PettingZoo's
  standard wrapper (`marl_uav.env`);
* `pettingzoo.make("parallel", "marl_uav/CoInference-v0", **kw)` — the parallel view;
* `gymnasium.make("marl_uav/CoInferenceJoint-v0", **kw)` — one centralised controller;
* `gymnasium.make("marl_uav/Router-v0", **kw)`, `"marl_uav/Experts-v0"`, `"marl_uav/UAV-v0"` — the
  one-part views (`marl_uav.single_agent_env(agent, others, **kw)`: that agent learns, the rest act
  by `others`, GI's parts by default).

`marl_uav.envs.make(id, **kw)` is the same as the PettingZoo call for the AEC id (and builds the
joint env for the joint id).
"""

from __future__ import annotations

from typing import Any

AEC_ID = "marl_uav/CoInference-v0"
JOINT_ID = "marl_uav/CoInferenceJoint-v0"
ONE_PART_IDS = {"router": "marl_uav/Router-v0", "experts": "marl_uav/Experts-v0", "uav": "marl_uav/UAV-v0"}
"""The Gymnasium ids of the one-part views, by learning agent."""

__all__ = ["AEC_ID", "JOINT_ID", "ONE_PART_IDS", "make", "register_envs"]


def register_envs() -> None:
    """Register the ids with PettingZoo's and Gymnasium's registries (idempotent)."""
    import gymnasium
    import pettingzoo

    if AEC_ID not in pettingzoo.aec_registry:
        pettingzoo.register("aec", AEC_ID, entry_point="marl_uav.envs.coinference:env")
    if AEC_ID not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", AEC_ID, entry_point="marl_uav.envs.coinference:parallel_env")
    if JOINT_ID not in gymnasium.registry:
        gymnasium.register(JOINT_ID, entry_point="marl_uav.envs.joint:CoInferenceJointEnv")
    for agent, env_id in ONE_PART_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="marl_uav:single_agent_env", kwargs={"agent": agent})


def make(env_id: str, *, parallel: bool = False, **kwargs: Any) -> Any:
    """Build a registered env by id: the AEC env (or, with parallel=True, the parallel env) for
    `marl_uav/CoInference-v0`, the Gymnasium joint env for `marl_uav/CoInferenceJoint-v0`."""
    register_envs()
    if env_id == JOINT_ID:
        import gymnasium

        return gymnasium.make(env_id, **kwargs)
    import pettingzoo

    return pettingzoo.make("parallel" if parallel else "aec", env_id, **kwargs)


register_envs()
