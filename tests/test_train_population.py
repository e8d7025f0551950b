"""Population training (`marl_uav.training.population`): every member ends bit-identical to its
single run (parameter hash and log, every preset and both update paths), a killed population
resumes to the uninterrupted result, bad members are one-line errors that write nothing, and
`marl-uav sweep --population` / `marl-uav train --seeds` give the single runs' records."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from marl_uav.cli import main
from marl_uav.experiments.config import ExperimentConfig, GridAxis
from marl_uav.experiments.runner import RESULT, plan_runs, population_groups, run_sweep
from marl_uav.runs.evaluate import load_policy
from marl_uav.schema import ConfigError
from marl_uav.training import trainer as trainer_mod
from marl_uav.training.config import PRESETS, load_run_config
from marl_uav.training.population import MEMBER_FIELDS, train_population
from marl_uav.training.trainer import train

from .conftest import TINY_PLANNED, TINY_RUN_SCENARIO

TINY = [
    *TINY_RUN_SCENARIO,
    "train.episodes=10",
    "train.warmup_episodes=3",
    "train.batch_episodes=3",
    "train.replay_episodes=6",
    "train.checkpoint_every=3",
    "train.tensorboard=false",
    "train.diagnostics_every=4",
]


def _hash(run_dir: Path) -> str:
    return json.loads((run_dir / "metrics.json").read_text())["training"]["parameter_hash"]


def _log(run_dir: Path) -> list[list[str]]:
    """log.csv without its wall-time column (the one value that depends on the machine)."""
    return [line.split(",")[:-1] for line in (run_dir / "log.csv").read_text().splitlines()]


def _members(extra: list[str], per_member: list[list[str]]) -> list[Any]:
    return [load_run_config(None, [*TINY, *extra, *m]) for m in per_member]


SEEDS = [["train.seed=0"], ["train.seed=1"], ["train.seed=5"]]
CASES = {
    **{name: (list(PRESETS[name]), SEEDS) for name in ("hdrl_moe", "hdrl", "hdrl_ue", "ft", "gi", "decentralised")},
    "paper_update": (["--config-file", "configs/train/paper_update.yaml"], SEEDS[:2]),
    "lagrangian_dmax_schedule": (
        ["train.constraint=lagrangian", "train.episodes_per_collect=2"],
        [
            ["train.seed=0", "scenario.reward.d_max_m=30"],
            [
                "train.seed=0",
                "scenario.reward.d_max_m=300",
                "train.tau_xi0=1.0",
                "train.decay=0.9",
                "train.lr_actor=0.001",
                "train.lr_critic=0.002",
            ],
        ],
    ),
    "state_critic_aec": (["train.critic_input=state", "train.collector=aec"], SEEDS[:2]),
    "random_parts": (["train.team.router=random"], SEEDS[:2]),
    "excursions": (["train.excursion_share=0.5"], SEEDS[:2]),
    "planned": (TINY_PLANNED, SEEDS[:2]),
}


def _cfgs(case: str) -> list[Any]:
    extra, per = CASES[case]
    if extra[:1] == ["--config-file"]:
        root = Path(__file__).resolve().parents[1]
        return [load_run_config(root / extra[1], [*TINY, *m]) for m in per]
    return _members(extra, per)


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_members_are_bit_identical_to_their_single_runs(tmp_path: Path, case: str) -> None:
    cfgs = _cfgs(case)
    members = train_population(cfgs, [tmp_path / f"m{i}" for i in range(len(cfgs))], progress=False)
    singles = [train(c, tmp_path / f"s{i}", progress=False) for i, c in enumerate(cfgs)]
    hashes = [_hash(m) for m in members]
    assert hashes == [_hash(s) for s in singles]
    assert len(set(hashes)) == len(hashes)  # the members really differ
    for m, s in zip(members, singles):
        assert _log(m) == _log(s)
        assert sorted(p.name for p in m.iterdir()) == sorted(p.name for p in s.iterdir())
        a = json.loads((m / "metrics.json").read_text())["training"]
        b = json.loads((s / "metrics.json").read_text())["training"]
        assert a.keys() == b.keys()


_THREADED = """
import json, sys
from pathlib import Path
from tests.test_train_population import _cfgs, _hash, _log
from marl_uav.training.population import train_population
from marl_uav.training.trainer import train
case, tmp = sys.argv[1], Path(sys.argv[2])
cfgs = _cfgs(case)
threaded = train_population(cfgs, [tmp / f"t{i}" for i in range(len(cfgs))], progress=False, threads=3)
singles = [train(c, tmp / f"s{i}", progress=False) for i, c in enumerate(cfgs)]
print(json.dumps({k: [[_hash(d), _log(d)] for d in v] for k, v in (("threaded", threaded), ("single", singles))}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("case", ["hdrl_moe", "lagrangian_dmax_schedule"])
def test_members_updated_on_threads_are_bit_identical(tmp_path: Path, case: str) -> None:
    """In a fresh process, as `marl-uav sweep --population` runs: inside a long test process on an
    AVX2 machine, after other tests' torch work, member 0 of the Lagrangian case came out with
    another (each time the same) hash in 2 of about 10 tries (docs/training.md, population)."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    p = subprocess.run(
        [sys.executable, "-c", _THREADED, case, str(tmp_path)], capture_output=True, text=True, cwd=root, timeout=600
    )
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["threaded"] == out["single"]
    cfgs = _cfgs(case)
    with pytest.raises(ConfigError, match="threads must be >= 1"):
        train_population(cfgs[:2], [tmp_path / "x", tmp_path / "y"], threads=0)


def test_a_member_is_a_single_run(tmp_path: Path) -> None:
    """A member's directory loads as a policy and resumes (extended) as a single run would."""
    cfgs = _members([], SEEDS[:2])
    m = train_population(cfgs, [tmp_path / "m0", tmp_path / "m1"], progress=False)[1]
    cfg, team = load_policy(m)
    assert cfg.train.loop.seed == 1 and team is not None
    longer = load_run_config(None, [*TINY, "train.seed=1", "train.episodes=13"])
    assert _hash(train(longer, m, resume=True, progress=False)) == _hash(train(longer, tmp_path / "s", progress=False))


class _Killed(Exception):
    pass


@pytest.mark.slow
def test_killed_population_resumes_bit_identical(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfgs = _members(["train.constraint=lagrangian"], SEEDS)
    whole = [_hash(d) for d in train_population(cfgs, [tmp_path / f"w{i}" for i in range(3)], progress=False)]
    calls: list[int] = []

    def kill(done: int) -> None:  # member 0 and 1 pass episode 7, member 2 is killed there
        calls.append(done)
        if done >= 7 and calls.count(7) == 3:
            raise _Killed

    monkeypatch.setattr(trainer_mod, "_after_chunk", kill)
    outs = [tmp_path / f"k{i}" for i in range(3)]
    with pytest.raises(_Killed):
        train_population(cfgs, outs, progress=False)
    monkeypatch.undo()
    from marl_uav.training.checkpoint import load_latest_checkpoint

    assert [int(load_latest_checkpoint(o)[0]["episode"]) for o in outs] == [6, 6, 6]
    with pytest.raises(ConfigError, match="--resume"):
        train_population(cfgs, outs, progress=False)
    resumed = train_population(cfgs, outs, resume=True, progress=False)
    assert [_hash(d) for d in resumed] == whole
    for d in resumed:
        assert [int(r[0]) for r in _log(d)[1:]] == list(range(10))


@pytest.mark.slow
def test_members_resumed_at_different_episodes(tmp_path: Path) -> None:
    """One member already done, one half-way, one new: each ends as its single run."""
    cfgs = _members([], SEEDS)
    short = [load_run_config(None, [*TINY, *SEEDS[1], "train.episodes=5"])]
    train(cfgs[0], tmp_path / "m0", progress=False)
    train(short[0], tmp_path / "m1", progress=False)
    got = train_population(cfgs, [tmp_path / f"m{i}" for i in range(3)], resume=True, progress=False)
    assert [_hash(d) for d in got] == [_hash(train(c, tmp_path / f"s{i}", progress=False)) for i, c in enumerate(cfgs)]


@pytest.mark.parametrize(
    ("second", "named"),
    [
        (["train.seed=1", "train.tau_critic=0.01"], "train.optim.tau_critic"),
        (["train.seed=1", "scenario.gds.count=4", "scenario.offload.max_offload=2"], "scenario.gds.count"),
        (["train.team.router=greedy_entropy"], "train.team.router"),
        (["train.episodes=12"], "train.loop.episodes"),
    ],
)
def test_members_differing_elsewhere_are_refused_before_writing(tmp_path: Path, second: list[str], named: str) -> None:
    cfgs = [load_run_config(None, TINY), load_run_config(None, [*TINY, *second])]
    with pytest.raises(ConfigError, match=named) as err:
        train_population(cfgs, [tmp_path / "a", tmp_path / "b"], progress=False)
    assert "\n" not in str(err.value) and "train.loop.seed" in str(err.value)  # says what is allowed
    assert list(tmp_path.iterdir()) == []


def test_bad_population_arguments(tmp_path: Path) -> None:
    cfg = load_run_config(None, TINY)
    with pytest.raises(ConfigError, match="share an output"):
        train_population([cfg, cfg], [tmp_path / "a", tmp_path / "a"], progress=False)
    with pytest.raises(ConfigError, match="2 configs but 1"):
        train_population([cfg, cfg], [tmp_path / "a"], progress=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError):  # a member's --out is a file: nothing is written for the others
        train_population(
            [cfg, load_run_config(None, [*TINY, "train.seed=1"])], [tmp_path / "b", tmp_path / "file"], progress=False
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.mark.parametrize("every", [50, 3])
def test_a_non_finite_member_stops_the_population_and_keeps_only_checkpoints(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, every: int
) -> None:
    """Member 1's critic turns NaN at its 5th update: the population stops with the single run's
    error; with no checkpoint yet nothing is left, else each member keeps its last good one."""
    import torch

    from marl_uav.hdrl.learner import Learner
    from marl_uav.training.rundir import NonFiniteError

    original = Learner.update

    def blow_up(self: Learner, *args: Any, **kwargs: Any) -> Any:
        stats = original(self, *args, **kwargs)
        if self.cfg.loop.seed == 1 and self.updates >= 5:
            with torch.no_grad():
                next(self.critics.parameters()).view(-1)[0] = float("nan")
        return stats

    monkeypatch.setattr(Learner, "update", blow_up)
    cfgs = [load_run_config(None, [*TINY, f"train.checkpoint_every={every}", *m]) for m in SEEDS[:2]]
    with pytest.raises(NonFiniteError, match="non-finite"):
        train_population(cfgs, [tmp_path / "a", tmp_path / "b"], progress=False)
    if every == 50:
        assert list(tmp_path.iterdir()) == []
    else:
        from marl_uav.training.checkpoint import load_latest_checkpoint

        assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]
        assert int(load_latest_checkpoint(tmp_path / "b")[0]["episode"]) == 6
        assert not (tmp_path / "b" / "policy.pt").exists()


# -- the sweep and the command line ---------------------------------------------------------------
FAST = [
    *TINY_RUN_SCENARIO[:4],
    "train.episodes=6",
    "train.warmup_episodes=2",
    "train.batch_episodes=2",
    "train.tensorboard=false",
    "eval.episodes=4",
]


def _exp() -> ExperimentConfig:
    return ExperimentConfig(
        name="pop",
        methods=("hdrl_moe", "gi"),
        seeds=(0, 1),
        overrides=tuple(FAST),
        grid=(GridAxis(key="scenario.reward.d_max_m", values=(300.0, 800.0)),),
    )


def test_population_groups() -> None:
    specs = plan_runs(_exp())
    groups = population_groups(specs)
    # d_max_m and the seed are member fields: one population per method
    assert "scenario.reward.d_max_m" in MEMBER_FIELDS
    assert [[s.run_id for s in g] for g in groups] == [
        [s.run_id for s in specs if s.method == m] for m in ("hdrl_moe", "gi")
    ]
    lr = plan_runs(
        ExperimentConfig(
            name="x",
            methods=("hdrl_moe",),
            seeds=(0, 1),
            overrides=tuple(FAST),
            grid=(GridAxis(key="train.tau_critic", values=(0.001, 0.002)),),
        )
    )
    assert [len(g) for g in population_groups(lr)] == [2, 2]
    # a cap cuts a group into near-equal populations, plan order kept
    cut = population_groups(specs, max_members=3)
    assert [len(g) for g in cut] == [2, 2, 2, 2]
    assert [s for g in cut for s in g] == [s for g in groups for s in g]
    with pytest.raises(ConfigError, match="--population-size"):
        population_groups(specs, max_members=0)


@pytest.mark.slow
def test_sweep_population_writes_the_single_runs_records(tmp_path: Path) -> None:
    exp = _exp()
    run_sweep(exp, tmp_path / "plain", progress=False)
    run_sweep(exp, tmp_path / "pop", progress=False, population=True)
    for spec in plan_runs(exp):
        a = json.loads((tmp_path / "plain" / "runs" / spec.run_id / RESULT).read_text())
        b = json.loads((tmp_path / "pop" / "runs" / spec.run_id / RESULT).read_text())
        assert b.keys() - a.keys() == {"population_members"} and a.keys() <= b.keys()
        assert b["population_members"] == 4  # 2 seeds x 2 d_max (a member field) share the wall in train_s
        for key in ("metrics", "bounds", "overrides", "config", "run_id", "seed"):
            assert a[key] == b[key], (spec.run_id, key)
    # a finished member is skipped, an unfinished one trains again (alone in its population)
    gone = plan_runs(exp)[1]
    (tmp_path / "pop" / "runs" / gone.run_id / RESULT).unlink()
    before = {
        s.run_id: (tmp_path / "pop" / "runs" / s.run_id / RESULT).stat().st_mtime_ns
        for s in plan_runs(exp)
        if s.run_id != gone.run_id
    }
    run_sweep(exp, tmp_path / "pop", progress=False, population=True)
    after = {r: (tmp_path / "pop" / "runs" / r / RESULT).stat().st_mtime_ns for r in before}
    assert before == after
    assert (tmp_path / "pop" / "runs" / gone.run_id / RESULT).is_file()
    with pytest.raises(ConfigError, match="--population"):
        run_sweep(exp, tmp_path / "ray", progress=False, population=True, backend="ray")


def test_cli_train_seeds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sets = [a for s in TINY for a in ("--set", s)]
    assert main(["train", *sets, "--seeds", "0,2", "--out", str(tmp_path / "p"), "--no-progress"]) == 0
    assert "2 seeds" in capsys.readouterr().out
    single = train(load_run_config(None, [*TINY, "train.seed=2"]), tmp_path / "s", progress=False)
    assert _hash(tmp_path / "p" / "seed2") == _hash(single)
    assert main(["train", *sets, "--seeds", "0,x", "--out", str(tmp_path / "q")]) == 2
    assert "--seeds" in capsys.readouterr().err
    assert not (tmp_path / "q").exists()


def test_cli_sweep_population(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from marl_uav.schema import dump_yaml

    exp = ExperimentConfig(name="cli", methods=("hdrl_moe",), seeds=(0, 1), overrides=tuple(FAST))
    dump_yaml(exp, tmp_path / "exp.yaml")
    out = tmp_path / "sweep"
    args = ["sweep", "--config", str(tmp_path / "exp.yaml"), "--out", str(out), "--no-progress"]
    assert main([*args, "--population", "--population-size", "2"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["runs_finished"] == 2
    assert "--population --population-size 2" in results["command"]
    single = train(load_run_config(None, [*FAST, "train.seed=1"]), tmp_path / "s", progress=False)
    assert _hash(out / "runs" / plan_runs(exp)[1].run_id / "train") == _hash(single)
    capsys.readouterr()
    assert main([*args, "--population", "--population-size", "0"]) == 2
    assert "--population-size" in capsys.readouterr().err
