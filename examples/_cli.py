"""The shared command line of the recipes: --steps, --seed, --synthetic (+ a recipe's own flags).

`--steps` is the training budget in agent-steps in every recipe: one action of one agent handed
to the env (an AEC turn; in the parallel view every agent's action each slot; one joint action;
one router decision in the one-part view). A recipe whose library counts something else converts
(`agent_steps_per_frame`)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

SYNTHETIC = ["scenario.data.table=synthetic", "scenario.data.synthetic_samples=200"]
"""Overrides for the synthetic logit table (no shipped table needed; what the tests use)."""


def cli(
    doc: str,
    default_steps: int,
    run: Callable[[argparse.Namespace, list[str] | None], str],
    extra: Callable[[argparse.ArgumentParser], Any] | None = None,
) -> None:
    p = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    p.add_argument(
        "--steps",
        type=int,
        default=default_steps,
        help=f"training budget in agent-steps: one agent's action handed to the env (default {default_steps})",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--synthetic", action="store_true", help="use the synthetic logit table")
    if extra is not None:
        extra(p)
    a = p.parse_args()
    print(run(a, SYNTHETIC if a.synthetic else None))


def frames_for(agent_steps: int, agents_per_frame: int) -> int:
    """The library's frames (env steps) for a budget of `agent_steps` when each frame carries
    `agents_per_frame` agents' actions (rounded up: at least the budget)."""
    return -(-agent_steps // agents_per_frame)
