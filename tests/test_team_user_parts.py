"""Your own part beside learned ones: `train.team.<group>` takes an import path `pkg.mod:Class`
(with `<group>_kwargs`), checked when the config is read; the learned heading and experts train
beside a router class defined here, from the CLI and from Python (`train(cfg, out, parts=…)`),
and the saved run reloads and evaluates it — once the user trusts the module (`agents.trust`;
tests/test_trust.py: a run directory alone imports nothing)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.trust import allowed_parts
from marl_uav.cli import main
from marl_uav.runs.evaluate import load_policy
from marl_uav.schema import ConfigError
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import train

from .conftest import TINY_TRAIN as TINY

ROOT = Path(__file__).resolve().parents[1]
PATH = "tests.test_team_user_parts:RotatingRouter"


class RotatingRouter:
    """A user's router: prefers GD (period + offset) mod K, then the next ones (batched, B rows)."""

    built: list[int] = []

    def __init__(self, offset: int = 0) -> None:
        self.offset = offset
        RotatingRouter.built.append(offset)

    def scores(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        k = world.num_gds
        first = (int(st.slot) // world.cfg.timing.n_sync + self.offset) % k
        order = (np.arange(k) - first) % k  # 0 for the preferred GD
        return np.broadcast_to(-order.astype(np.float64), (st.batch, k)).copy()


class NotARouter:
    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        return np.zeros(st.batch)


@pytest.fixture(autouse=True)
def _trusted() -> Iterator[None]:
    """These tests name this module's parts in code: they trust it (and the missing package)."""
    with allowed_parts(["tests.test_team_user_parts", "no_such_pkg"]):
        yield


def _team(router: str, **kwargs: int) -> list[str]:
    return [f"train.team.router={router}", *(f"train.team.router_kwargs.{k}={v}" for k, v in kwargs.items())]


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def test_a_user_router_trains_beside_learned_heading_and_experts_from_python(tmp_path: Path) -> None:
    cfg = load_run_config(None, list(TINY))
    RotatingRouter.built.clear()
    out = train(cfg, tmp_path / "py", progress=False, parts={"router": (RotatingRouter, {"offset": 1})})
    assert RotatingRouter.built and set(RotatingRouter.built) == {1}  # the trainer acted with it
    saved = yaml.safe_load((out / "config.yaml").read_text())["train"]["team"]
    assert saved["router"] == PATH and saved["router_kwargs"] == {"offset": 1}
    assert saved["heading"] == saved["experts"] == "learned"
    training = _metrics(out)["training"]
    assert training["trained"] and training["updates"] > 0 and training["method"] == f"team:router={PATH}"
    # the saved run reloads its router by the recorded path, with the recorded kwargs
    RotatingRouter.built.clear()
    _, policy = load_policy(out)
    assert isinstance(policy.router, RotatingRouter) and policy.router.offset == 1
    # the same run from the config keys trains bit-identically
    cfg2 = load_run_config(None, [*TINY, *_team(PATH, offset=1)])
    out2 = train(cfg2, tmp_path / "cfg", progress=False)
    assert _metrics(out2)["training"]["parameter_hash"] == training["parameter_hash"]
    # and the router matters: another offset trains to other parameters
    out3 = train(cfg2, tmp_path / "other", progress=False, parts={"router": (RotatingRouter, {"offset": 2})})
    assert _metrics(out3)["training"]["parameter_hash"] != training["parameter_hash"]


@pytest.mark.slow
def test_a_user_router_trains_and_evaluates_from_the_cli(tmp_path: Path) -> None:
    out = tmp_path / "cli"
    sets = [a for s in [*TINY, *_team(PATH, offset=2)] for a in ("--set", s)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "marl_uav.cli", "train", "--out", str(out), "--no-progress", *sets]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"trained team:router={PATH}" in done.stdout
    ev = [sys.executable, "-m", "marl_uav.cli", "evaluate", str(out), "--json"]
    done = subprocess.run(ev, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    err = done.stderr.strip().splitlines()  # the run directory alone does not import its router
    assert done.returncode == 2 and len(err) == 1 and "--trust-parts tests.test_team_user_parts" in err[0]
    ev.insert(-1, "--trust-parts=tests.test_team_user_parts")
    done = subprocess.run(ev, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["method"] == f"team:router={PATH}" and 0.0 <= result["metrics"]["accuracy"] <= 1.0


@pytest.mark.parametrize(
    ("router", "kwargs", "message"),
    [
        ("no_such_pkg.routers:R", {}, r"train\.team\.router: cannot import .*module 'no_such_pkg' not found"),
        ("tests.test_team_user_parts:Missing", {}, r"train\.team\.router: module 'tests.test_team_user_parts' has no"),
        ("tests.test_team_user_parts:NotARouter", {}, r"is not a RouterPart: it has no method scores\(\)"),
        ("tests.test_team_user_parts:_team", {}, r"is a function, not a class"),
        (PATH, {"window": 3}, r"train\.team\.router_kwargs: .*RotatingRouter\(window\) does not fit its constructor"),
        ("greedy_entropy", {"offset": 1}, r"router_kwargs: only an import-path part takes kwargs"),
        ("greedy", {}, r"train\.team\.router: 'greedy' is not one of \['learned', 'greedy_entropy', 'random'\]"),
    ],
)
def test_bad_user_parts_are_one_line_config_errors(router: str, kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as err:
        load_run_config(None, [*TINY, *_team(router, **kwargs)])
    assert "\n" not in str(err.value)


def test_parts_must_be_importable_by_the_path_the_run_records(tmp_path: Path) -> None:
    class Local(RotatingRouter):
        pass

    cfg = load_run_config(None, list(TINY))
    with pytest.raises(ConfigError, match=r"parts\['router'\]: .*Local is defined inside a function"):
        train(cfg, tmp_path / "x", progress=False, parts={"router": Local})
    with pytest.raises(ConfigError, match=r"parts: unknown group\(s\) \['gating'\]"):
        train(cfg, tmp_path / "x", progress=False, parts={"gating": RotatingRouter})
    assert not (tmp_path / "x").exists()


def test_the_cli_names_a_bad_part_in_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    args = ["train", "--out", str(tmp_path / "o"), "--no-progress", "--set", "train.team.experts=nope.mod:X"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "train.team.experts: cannot import 'nope.mod:X'" in err
