"""The algorithm's package (`marl_uav/hdrl/`) reads on its own: its steps take a context, not the
learner; the trainer's config is a few typed parts with each mode tested once; the short and
full spellings of a train key are one key."""

from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import pytest

from marl_uav.hdrl import paths
from marl_uav.hdrl.config import (
    FIELD_PART,
    PARTS,
    TrainConfig,
    UpdateConfig,
    canonical_override,
    canonical_train_key,
    nest_train,
)
from marl_uav.hdrl.context import UpdateContext
from marl_uav.schema import ConfigError, to_dict
from marl_uav.training.config import RunConfig, load_run_config, upgrade_saved_config

ROOT = Path(__file__).resolve().parents[1]
HDRL = ROOT / "marl_uav" / "hdrl"
SOURCES = sorted([*(ROOT / "marl_uav").rglob("*.py"), *(ROOT / "agents").rglob("*.py")])


def test_no_type_ignore_in_the_algorithm() -> None:
    bad = [
        f"{p.name}:{i}"
        for p in HDRL.glob("*.py")
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if "type: ignore" in line
    ]
    assert not bad, bad


def _annotations(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    args = [*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs]
    return [ast.unparse(a.annotation) for a in args if a.annotation is not None]


def test_no_function_of_the_algorithm_takes_the_learner() -> None:
    """Every step is a function of (context, inputs, networks): none takes the Learner."""
    takes = []
    for path in HDRL.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if any("Learner" in a for a in _annotations(node)):
                    takes.append(f"{path.name}:{node.name}")
    assert not takes, takes
    steps = [paths.update_inputs, paths.targets, paths.critic_loss, paths.actor_loss, paths.live_inference]
    for step in steps:  # the reader's sanity: the steps are found and do take the context
        assert step.__annotations__["ctx"] in ("UpdateContext", UpdateContext)


def test_train_config_is_a_few_typed_parts_with_unique_field_names() -> None:
    fields = [f.name for f in dataclasses.fields(TrainConfig)]
    assert len(fields) <= 8 and fields == ["team", *PARTS]
    names = [f.name for cls in PARTS.values() for f in dataclasses.fields(cls)]
    assert len(names) == len(set(names)) == len(FIELD_PART)  # the short form names one key
    assert not set(names) & set(PARTS)  # and never a part


MODES = {
    "critic_input": "state",
    "critic_arch": "factorised",
    "actor_arch": "equivariant",
    "expert_mask": "outlook",
    "update_path": "paper",
    "collector": "aec",
    "constraint": "lagrangian",
    "router_update": "gating",
    "gating_gradient": "straight_through",
}
"""Each mode of the trainer's config and the value its one property tests."""


@pytest.mark.parametrize(("field", "value"), sorted(MODES.items()))
def test_each_mode_is_compared_once(field: str, value: str) -> None:
    """`grep` finds each mode's string compare once: in the property that names it."""
    pattern = re.compile(rf"\b{field}\s*[!=]=\s*[\"']")
    hits = [
        f"{p.relative_to(ROOT)}:{i}"
        for p in SOURCES
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if pattern.search(line)
    ]
    assert len(hits) == 1 and hits[0].startswith("marl_uav/hdrl/config.py"), hits


def test_the_short_and_the_full_form_are_one_key() -> None:
    assert canonical_train_key(["train", "episodes"]) == ["train", "loop", "episodes"]
    assert canonical_train_key(["train", "loop", "episodes"]) == ["train", "loop", "episodes"]
    assert canonical_train_key(["scenario", "seed"]) == ["scenario", "seed"]
    assert canonical_override("train.actor_gd_rows=768") == "train.update.actor_gd_rows=768"
    assert canonical_override("train.team.router=learned") == "train.team.router=learned"
    short = load_run_config(None, ["train.episodes=7", "train.gating_step=0.5"])
    full = load_run_config(None, ["train.loop.episodes=7", "train.update.gating_step=0.5"])
    assert short == full and short.train.loop.episodes == 7 and short.train.update.gating_step == 0.5


def test_an_override_wins_over_the_file_whichever_form_either_uses(tmp_path: Path) -> None:
    short, full = tmp_path / "short.yaml", tmp_path / "full.yaml"
    short.write_text("train:\n  episodes: 9\n")
    full.write_text("train:\n  loop:\n    episodes: 9\n")
    for f in (short, full):
        for o in ("train.episodes=3", "train.loop.episodes=3"):
            assert load_run_config(f, [o]).train.loop.episodes == 3
        assert load_run_config(f).train.loop.episodes == 9


def test_a_key_given_in_both_forms_is_refused(tmp_path: Path) -> None:
    both = tmp_path / "both.yaml"
    both.write_text("train:\n  episodes: 9\n  loop:\n    episodes: 8\n")
    with pytest.raises(ConfigError, match=r"train.episodes and train.loop.episodes name one key"):
        load_run_config(both)
    with pytest.raises(ConfigError, match=r"train.loop is a section"):
        nest_train({"train": {"loop": 3, "episodes": 4}}, "x")


def test_a_flat_saved_config_upgrades_to_the_same_run_config() -> None:
    """A run directory written before the parts holds `train`'s fields flat: it loads as today's."""
    cfg = load_run_config(None, ["train.episodes=11", "train.actor_gd_rows=64", "train.constraint=lagrangian"])
    nested = to_dict(cfg)
    flat_train = {"team": nested["train"]["team"]}
    for part in PARTS:
        flat_train.update(nested["train"][part])
    old = {**nested, "train": flat_train}
    from marl_uav.schema import from_dict

    assert from_dict(RunConfig, upgrade_saved_config(old, "old")) == cfg


def test_a_rule_between_fields_of_one_part_lives_at_the_part() -> None:
    with pytest.raises(ConfigError, match="train.update.heading_residual_penalty"):
        UpdateConfig(update_path="paper", heading_residual_penalty=0.1)
    assert UpdateConfig(update_path="paper").gating_weight == 0.0
    assert UpdateConfig().gating_weight == 1.0 and UpdateConfig().residual_penalty == 0.05


def test_the_biggest_room_holds_at_most_18_percent_of_the_house() -> None:
    """A room: a folder of `marl_uav/` (or `agents/`), or a module at `marl_uav/`'s top."""
    rooms: dict[str, int] = {}
    for p in SOURCES:
        rel = p.relative_to(ROOT).parts
        room = rel[0] if rel[0] == "agents" else "/".join(rel[:2]) if len(rel) > 2 else "/".join(rel)
        rooms[room] = rooms.get(room, 0) + len(p.read_text().splitlines())
    total = sum(rooms.values())
    biggest = max(rooms, key=rooms.__getitem__)
    assert len(rooms) > 10 and rooms[biggest] <= 0.18 * total, (biggest, rooms[biggest], total)
