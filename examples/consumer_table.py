"""What each library's router and experts read at their own steps, with the switches its recipe uses.

For every library that is installed, one seeded episode with random actions goes through the
library's own wrapper — the same glue as its recipe — and counts the steps where the router (and
an expert) acted, its action was used, and the reward the library hands it for that step is non-zero:

* PettingZoo AEC (`reward_at_turn=False`, the mode for `last()` readers): `last()` at the agent's
  next turn, which a `last()`-based learner credits to the turn before (as RLlib's `PettingZooEnv` does);
* TorchRL `PettingZooWrapper` (AEC box view): the group's reward at the steps its `mask` marks;
* Tianshou `PettingZooEnv` (AEC box view, padded): the acting agent's entry of the step's rewards;
* SB3 via SuperSuit (parallel box view): the agent's vec-env reward at the steps its action was
  used (the router at decision slots, an expert when its GD was selected);
* TorchRL batched env (`marl_uav.torchrl_env`): the group's reward at the steps its `mask` marks
  (experts: `mask ∧ selected`);
* RLlib `PettingZooEnv` (the recipe's `make_env`): the reward dict of the step that returns the
  agent's next observation, credited to its previous action.

`python -m examples.consumer_table [--write]` prints the table (`--write` puts it into
docs/ecosystem.md between its markers); `tests/test_ecosystem.py` checks that every installed
library's counts are > 0 and equal the committed table.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
from collections.abc import Callable
from pathlib import Path

import numpy as np

SYNTHETIC = [
    "scenario.data.table=synthetic",
    "scenario.data.synthetic_samples=200",
    "scenario.flight.num_slots=16",
    "scenario.flight.mission_s=20.0",
    "scenario.reward.deviation_weight=0",
]
"""The synthetic logit table and a 16-slot mission (4 decisions): short enough for CI. No
deviation term (λ = 0): random headings would make every step's reward non-zero, so a non-zero
reward at a router or expert step here means the step carries a period's inference reward, the
return of a decision."""
SEED = 4
DOC = Path(__file__).resolve().parents[1] / "docs" / "ecosystem.md"
BEGIN, END = "<!-- consumer-rewards:begin -->", "<!-- consumer-rewards:end -->"

Counts = dict[str, tuple[int, int]]
"""group ("router", "experts") → (own steps with a non-zero reward, own steps)."""


def _add(counts: dict[str, list[int]], agent: str, reward: float) -> None:
    group = "router" if agent == "router" else ("experts" if agent.startswith("expert_") else None)
    if group is not None:
        c = counts.setdefault(group, [0, 0])
        c[0] += int(reward != 0.0)
        c[1] += 1


def _done(counts: dict[str, list[int]]) -> Counts:
    return {g: (c[0], c[1]) for g, c in sorted(counts.items(), reverse=True)}


def pettingzoo_last() -> Counts:
    import marl_uav

    env = marl_uav.env(overrides=SYNTHETIC, reward_at_turn=False)
    env.reset(seed=SEED)
    counts: dict[str, list[int]] = {}
    acted: set[str] = set()
    for agent in env.agent_iter():
        _, reward, term, trunc, _ = env.last()
        if agent in acted:  # last() here is what the agent's previous turn earned
            _add(counts, agent, float(reward))
        if term or trunc:
            env.step(None)
            continue
        acted.add(agent)
        env.step(env.action_space(agent).sample())
    return _done(counts)


def torchrl_wrapper() -> Counts:
    import torch

    from examples.torchrl_ppo import make_env

    torch.manual_seed(SEED)
    env = make_env("aec", SYNTHETIC, seed=SEED)
    td = env.rollout(max_steps=10_000)
    counts: dict[str, list[int]] = {}
    for group, members in env.group_map.items():
        mask = td[group, "mask"].numpy()
        reward = td["next", group, "reward"][..., 0].numpy()
        for i, agent in enumerate(members):
            for r in reward[mask[:, i], i]:
                _add(counts, agent, float(r))
    return _done(counts)


def tianshou_env() -> Counts:
    from examples.tianshou_ppo import make_env

    env = make_env(SYNTHETIC)
    obs, _ = env.reset(seed=SEED)
    space = env.action_space
    space.seed(SEED)
    counts: dict[str, list[int]] = {}
    done = False
    while not done:
        agent = obs["agent_id"]
        obs, rewards, term, trunc, _ = env.step(space.sample())
        _add(counts, agent, float(rewards[env.agent_idx[agent]]))
        done = bool(term or trunc)
    return _done(counts)


def sb3_supersuit() -> Counts:
    from examples.sb3_ppo_parallel import make_vec_env

    venv = make_vec_env(n_envs=1, overrides=SYNTHETIC)
    agents = list(venv.venv.vec_envs[0].par_env.possible_agents)
    obs, _ = venv.venv.reset(seed=SEED)
    venv.action_space.seed(SEED)
    counts: dict[str, list[int]] = {}
    par = venv.venv.vec_envs[0].par_env.unwrapped
    for _ in range(par.scenario.flight.num_slots):
        due = obs[:, 0] == 1.0  # is_due at observation index 0
        decision = bool(due[agents.index("router")])
        obs, rewards, dones, _ = venv.step(np.stack([venv.action_space.sample() for _ in agents]))
        # an expert's action is used when the router selected its GD in the same step
        selected = par.sim_state.selected_BK[0] if decision and not dones.any() else None
        for i, agent in enumerate(agents):
            used = due[i] and (not agent.startswith("expert_") or (selected is not None and selected[int(agent[7:])]))
            if used:
                _add(counts, agent, float(rewards[i]))
    return _done(counts)


def torchrl_batched() -> Counts:
    import torch

    import marl_uav

    torch.manual_seed(SEED)
    env = marl_uav.torchrl_env(overrides=SYNTHETIC, num_envs=1, seed=SEED)
    td = env.rollout(max_steps=10_000)
    used = {"router": td["router", "mask"], "experts": td["experts", "mask"] & td["next", "experts", "selected"]}
    counts: dict[str, list[int]] = {}
    for group, members in env.group_map.items():
        if group not in used:
            continue
        reward = td["next", group, "reward"][0, ..., 0].numpy()
        mask = used[group][0].numpy()
        for i, agent in enumerate(members):
            for r in reward[mask[:, i], i]:
                _add(counts, agent, float(r))
    return _done(counts)


def rllib_env() -> Counts:
    from examples.rllib_ppo import make_env

    env = make_env("aec", SYNTHETIC)
    obs, _ = env.reset(seed=SEED)
    env.action_space.seed(SEED)
    counts: dict[str, list[int]] = {}
    acted: set[str] = set()
    while True:
        agent = next(iter(obs))
        acted.add(agent)
        obs, rew, term, trunc, _ = env.step({agent: env.action_space[agent].sample()})
        for a, r in rew.items():  # RLlib credits rew[a] to a's previous action (at the end: everyone's last)
            if a in acted:
                _add(counts, a, float(r))
        if term.get("__all__") or trunc.get("__all__"):
            return _done(counts)


LIBRARIES: list[tuple[str, str, str, str, Callable[[], Counts]]] = [
    ("PettingZoo `last()`", "pettingzoo", "AEC `reward_at_turn=False`", "0", pettingzoo_last),
    ("TorchRL `PettingZooWrapper`", "torchrl", "AEC `box_actions=True`", "1", torchrl_wrapper),
    ("Tianshou `PettingZooEnv`", "tianshou", "AEC `box_actions=True`, padded", "1 (pad, pad, clip)", tianshou_env),
    ("SB3 via SuperSuit", "stable_baselines3", "parallel `box_actions=True`", "3 (the chain)", sb3_supersuit),
    ("TorchRL batched env", "torchrl", "`marl_uav.torchrl_env()` (B = 1)", "0", torchrl_batched),
    ("RLlib `PettingZooEnv`", "ray.rllib", "AEC `reward_at_turn=False`", "1", rllib_env),
]
"""(library, module it needs, view, glue lines, measurement)."""


def _version(module: str) -> str | None:
    """The installed version of the library behind `module`, or None where it cannot be imported
    (not installed, or installed without what it needs: `ray` without RLlib's `dm-tree`)."""
    try:
        importlib.import_module(module)
    except ImportError:
        return None
    top = module.split(".")[0]
    dist = {"stable_baselines3": "stable-baselines3"}.get(top, top)
    return importlib.metadata.version(dist)


def measure() -> dict[str, tuple[str, Counts] | None]:
    """library → (version, counts), or None where it is not installed."""
    out: dict[str, tuple[str, Counts] | None] = {}
    for name, module, _, _, fn in LIBRARIES:
        version = _version(module)
        out[name] = None if version is None else (version, fn())
    return out


def _cell(c: tuple[int, int] | None) -> str:
    return "—" if c is None else f"{c[0]} of {c[1]}"


def table(results: dict[str, tuple[str, Counts] | None], previous: dict[str, str] | None = None) -> str:
    """The markdown table; a library not installed keeps its `previous` row (or says not run)."""
    lines = [
        "| library | version | view (switches) | glue lines | router: own steps with reward ≠ 0 | "
        "experts: own steps with reward ≠ 0 |",
        "|---|---|---|---|---|---|",
    ]
    for name, _, view, glue, _ in LIBRARIES:
        got = results.get(name)
        if got is None:
            lines.append(
                (previous or {}).get(name) or f"| {name} | not installed | {view} | {glue} | not run | not run |"
            )
            continue
        version, counts = got
        router, experts = counts.get("router"), counts.get("experts")
        lines.append(f"| {name} | {version} | {view} | {glue} | {_cell(router)} | {_cell(experts)} |")
    return "\n".join(lines)


def committed_rows(text: str | None = None) -> dict[str, str]:
    """The committed table's rows by library name."""
    text = DOC.read_text() if text is None else text
    block = text.split(BEGIN, 1)[1].split(END, 1)[0]
    return {row.split("|")[1].strip(): row for row in block.strip().splitlines()[2:]}


def write(results: dict[str, tuple[str, Counts] | None]) -> None:
    text = DOC.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    DOC.write_text(f"{head}{BEGIN}\n{table(results, committed_rows(text))}\n{END}{tail}")


def main(write_doc: bool = False) -> dict[str, tuple[str, Counts] | None]:
    results = measure()
    if write_doc:
        write(results)
    return results


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument("--write", action="store_true", help="write the table into docs/ecosystem.md")
    a = p.parse_args()
    res = main(a.write)
    print(table(res, committed_rows()))
