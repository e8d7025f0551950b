"""Each concept spelled once: the methods, the shared command-line options, the log reader, the
atomic torch write; and progress that never writes carriage returns into a piped log."""

from __future__ import annotations

import argparse
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from marl_uav.cli import build_parser
from marl_uav.experiments import section_v
from marl_uav.files import TEMP_PREFIX
from marl_uav.progress import Steps, bars_wanted, is_terminal
from marl_uav.schema import read_yaml
from marl_uav.torchio import torch_save_atomic
from marl_uav.training.config import METHODS, PRESETS, RunConfig
from marl_uav.training.rundir import log_columns, read_log

from .conftest import TINY_TRAIN

REPO = Path(__file__).resolve().parents[1]


def test_the_methods_are_listed_once() -> None:
    """`METHODS` is the one list of the paper's methods: distinct, the default team first, one
    preset each in its order, and the only names the shipped experiment files use."""
    assert len(set(METHODS)) == len(METHODS) and METHODS[0] == RunConfig().method
    assert tuple(PRESETS) == METHODS  # one preset per method, in the same order
    experiments = sorted((REPO / "configs" / "experiments").glob("*.yaml"))
    assert experiments
    for path in experiments:
        named = read_yaml(path).get("methods", [])
        assert set(named) <= set(METHODS), (path.name, sorted(set(named) - set(METHODS)))
    report = {"experiment_config": {"methods": list(reversed(METHODS))}}
    assert section_v._methods(report) == list(METHODS)  # the §V figures list them in that order
    for m in METHODS:
        assert RunConfig().with_method(m).method == m


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


@pytest.mark.parametrize(
    ("command", "options"),
    [
        ("train", {"--config", "--set", "--out", "--no-progress"}),
        ("run", {"--config", "--set", "--out", "--no-progress"}),
        ("evaluate", {"--no-progress"}),
        ("sweep", {"--config", "--set", "--out", "--no-progress"}),
        ("plot", {"--out"}),
        ("report", {"--config", "--out"}),
        ("bounds", {"--config", "--set"}),
        ("prepare", {"--config", "--set", "--out", "--no-progress"}),
        ("probe-ratios", {"--out"}),
        ("scenario", {"--config", "--set", "--out"}),
        ("bench", {"--set"}),
    ],
)
def test_shared_options_mean_the_same_everywhere(command: str, options: set[str]) -> None:
    """Every command's --config / --set / --out / --no-progress land in the same attributes."""
    sub = _subparsers(build_parser())[command]
    by_flag = {flag: a for a in sub._actions for flag in a.option_strings}
    assert options <= set(by_flag), sorted(options - set(by_flag))
    dests = {"--config": "config", "--set": "overrides", "--out": "out", "--no-progress": "no_progress"}
    for flag in options:
        assert by_flag[flag].dest == dests[flag], (command, flag)
    if "--set" in options:
        assert isinstance(by_flag["--set"], argparse._AppendAction) and by_flag["--set"].metavar == "KEY=VALUE"
    if "--config" in options:
        assert by_flag["--config"].type is Path
    if "--out" in options:
        assert by_flag["--out"].type is Path


def test_report_writes_beside_the_runs_by_default() -> None:
    parser = build_parser()
    args = parser.parse_args(["report", "--sweep", "runs/x"])
    assert args.out == Path("runs/report")
    assert parser.parse_args(["report", "--sweep", "runs/x", "--out", "docs/results"]).out == Path("docs/results")


def _write_log(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_the_log_reader_drops_torn_rows(tmp_path: Path) -> None:
    """A kill can tear the last row: too few fields, an empty or half-written number, an extra
    field. The one reader keeps the complete rows only, for resume, plots and reports alike."""
    log = _write_log(
        tmp_path / "log.csv",
        "episode,reward,accuracy\n0,1.5,0.8\n1,2.5,0.9\n2,x,0.7\n3,1.0\n4,1,1,1\n5,3.5,0.95\n6,4.",
    )
    assert [r["episode"] for r in read_log(log)] == ["0", "1", "5"]
    assert [r["episode"] for r in read_log(log, upto=5)] == ["0", "1"]
    cols = log_columns(log)
    np.testing.assert_array_equal(cols["episode"], [0, 1, 5])
    np.testing.assert_array_equal(cols["reward"], [1.5, 2.5, 3.5])
    assert set(log_columns(log, ("episode", "accuracy"))) == {"episode", "accuracy"}
    with pytest.raises(ValueError, match="no column"):
        log_columns(log, ("episode", "lambda"))
    assert log_columns(tmp_path / "missing.csv") == {}
    assert log_columns(_write_log(tmp_path / "torn_only.csv", "episode,reward\n0,")) == {}


def test_plots_and_reports_read_a_torn_log(tmp_path: Path) -> None:
    from marl_uav.experiments.report import _log
    from marl_uav.runs.plots import plot_training_curve

    train_dir = tmp_path / "train"
    train_dir.mkdir()
    rows = "\n".join(f"{e},{e / 10:.2f},{0.5 + e / 100:.3f},{10.0 * e:.1f}" for e in range(30))
    _write_log(train_dir / "log.csv", f"episode,reward,accuracy,d_dev_m\n{rows}\n30,0.")
    out = plot_training_curve(train_dir / "log.csv", tmp_path / "curve.png", window=5)
    assert out.is_file() and out.stat().st_size > 0
    log = _log(train_dir)
    assert log is not None and len(log["episode"]) == 30 and log["episode"][-1] == 29  # "30,0." dropped


def test_torch_save_atomic_writes_whole_files_only(tmp_path: Path) -> None:
    path = torch_save_atomic({"w": torch.arange(3)}, tmp_path / "sub" / "x.pt")
    assert torch.equal(torch.load(path, weights_only=True)["w"], torch.arange(3))

    class Unpicklable:
        def __reduce__(self) -> str:
            raise RuntimeError("no")

    with pytest.raises(RuntimeError):
        torch_save_atomic(Unpicklable(), path)
    assert torch.equal(torch.load(path, weights_only=True)["w"], torch.arange(3))  # the old file stands
    assert not [p for p in path.parent.iterdir() if p.name.startswith(TEMP_PREFIX)]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_steps_draw_a_bar_on_a_terminal_and_plain_lines_in_a_pipe() -> None:
    tty = _Tty()
    steps = Steps(3, "evaluate x", stream=tty)
    for name in ("a", "b", "c"):
        steps.done(name)
    steps.close()
    assert "\r" in tty.getvalue()  # tqdm's bar
    pipe = io.StringIO()
    steps = Steps(3, "evaluate x", stream=pipe, min_interval_s=3600)
    for name in ("a", "b", "c"):
        steps.done(name)
    steps.close()
    assert "\r" not in pipe.getvalue()
    assert pipe.getvalue().splitlines() == [pipe.getvalue().splitlines()[0]]  # rate-limited: only the last
    assert pipe.getvalue().startswith("evaluate x: 3/3 steps (c done,")
    quiet = io.StringIO()
    steps = Steps(2, "x", stream=quiet, enabled=False)
    steps.done("a")
    steps.done("b")
    assert quiet.getvalue() == ""
    assert not is_terminal(io.StringIO()) and is_terminal(_Tty())


def test_bars_only_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert bars_wanted(True) is False
    monkeypatch.setattr(sys, "stderr", _Tty())
    assert bars_wanted(True) is True and bars_wanted(False) is False


@pytest.mark.slow
def test_piped_train_and_evaluate_leave_no_carriage_returns(tmp_path: Path) -> None:
    """The commands as a user pipes them (`… > log 2>&1`): no tqdm redraws in the file, and
    `evaluate` says it is working."""
    exe = [sys.executable, "-m", "marl_uav.cli"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    run = tmp_path / "run"
    sets = [a for s in TINY_TRAIN for a in ("--set", s)]
    with (tmp_path / "train.log").open("w") as fh:
        subprocess.run([*exe, "train", "--out", str(run), *sets], stdout=fh, stderr=fh, env=env, check=True)
    with (tmp_path / "evaluate.log").open("w") as fh:
        subprocess.run([*exe, "evaluate", str(run)], stdout=fh, stderr=fh, env=env, check=True)
    train_log = (tmp_path / "train.log").read_text()
    eval_log = (tmp_path / "evaluate.log").read_text()
    assert "\r" not in train_log and "trained hdrl_moe" in train_log
    assert "\r" not in eval_log
    assert f"evaluate {run}: 8/8 steps (genie_policy_path done," in eval_log


def test_the_performance_page_is_generated_from_its_json() -> None:
    """docs/results/perf.md is exactly what `marl-uav bench --markdown` renders from the committed
    bench.json (one table of performance figures, dated, with the machine)."""
    import json

    from marl_uav.tools.bench import perf_markdown

    results = REPO / "docs" / "results"
    payload = json.loads((results / "bench.json").read_text())
    assert payload["generated_utc"] and payload["machine"]["cpu_model"] and payload["rows"]
    assert (results / "perf.md").read_text() == perf_markdown(payload, json_name="bench.json")
    assert {r["section"] for r in payload["rows"]} >= {"env", "train", "train_population"}
    assert "5000-episode run K=4 (wall)" in {r["name"] for r in payload["rows"]}  # train_full
    training = (REPO / "docs" / "training.md").read_text()
    assert "results/perf.md" in training
    assert "marl-uav bench --json docs/results/bench.json --markdown docs/results/perf.md" in training


def test_training_doc_says_what_is() -> None:
    import re

    text = (REPO / "docs" / "training.md").read_text()
    for pattern in (r"\b20\d\d-\d\d-\d\d\b", r"\bused to\b", r"\bAn earlier run\b", r"default since", r", was 0\."):
        assert not re.search(pattern, text), pattern
    assert not re.search(r"\b\d+(\.\d+)? ep/s\b", text)  # throughput figures live in results/perf.md


def test_the_slow_marker_marks_tests_and_the_quick_loop_is_documented() -> None:
    """`slow` (declared in pyproject.toml) marks the long end-to-end tests, and docs/training.md
    shows the quick loop that leaves them out."""
    import tomllib

    markers = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]["markers"]
    assert any(m.startswith("slow:") for m in markers)
    marked = [p.name for p in sorted((REPO / "tests").glob("test_*.py")) if "@pytest.mark.slow" in p.read_text()]
    assert len(marked) >= 5, marked
    assert '.venv/bin/pytest -m "not slow"' in " ".join((REPO / "docs" / "training.md").read_text().split())


RUN_DIR_NAMES = ("config.yaml", "log.csv", "metrics.json", "checkpoint.pt", "checkpoint.prev.pt", "policy.pt")
"""The files of a training run directory, as they stand on disk (a test pins the format)."""
OTHER_RUN_NAMES = ("training_curve.png", "tensorboard", "comparison.md", "trajectories.png")
"""The figures and logs beside them (a `marl-uav run` directory's table and paths)."""
OTHER_DIRECTORIES = {
    "marl_uav/inference/train.py": {"checkpoint.pt"},  # `marl-uav prepare`'s work directory, not a run's
}


def _source_files() -> list[Path]:
    return sorted(p for pkg in ("marl_uav", "agents") for p in (REPO / pkg).rglob("*.py"))


def test_the_run_directory_names_are_spelled_once() -> None:
    """Every run-directory file name stands as a string in `marl_uav.training.rundir` only; the
    rest of the house imports it from there (docstrings may name the files)."""
    import ast

    from marl_uav.training import rundir

    assert {rundir.CONFIG, rundir.LOG, rundir.METRICS, rundir.CHECKPOINT, rundir.PREVIOUS, rundir.POLICY} == set(
        RUN_DIR_NAMES
    )
    assert {rundir.TRAINING_CURVE, rundir.TENSORBOARD, rundir.COMPARISON, rundir.TRAJECTORIES} == set(OTHER_RUN_NAMES)
    spelled = []
    for path in _source_files():
        rel = path.relative_to(REPO).as_posix()
        if rel == "marl_uav/training/rundir.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value in (*RUN_DIR_NAMES, *OTHER_RUN_NAMES):
                if node.value not in OTHER_DIRECTORIES.get(rel, set()):
                    spelled.append(f"{rel}:{node.lineno} {node.value!r}")
    assert not spelled, spelled


def test_json_is_written_one_way() -> None:
    """No module writes `json.dumps(...)` text to a file itself, passes its own NaN rule
    (`allow_nan`, `default=float`) or calls the older `schema.write_json_atomic`: every JSON file
    goes through `marl_uav.files.write_json`."""
    import ast

    def name(func: ast.expr) -> str:
        return func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""

    found = []
    for path in _source_files():
        rel = path.relative_to(REPO).as_posix()
        if rel in ("marl_uav/files.py", "marl_uav/schema.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            fn = name(node.func)
            if fn == "write_json_atomic":
                found.append(f"{rel}:{node.lineno} write_json_atomic")
            if fn in ("dump", "dumps") and any(k.arg in ("allow_nan", "default") for k in node.keywords):
                if not any(k.arg == "default" and name(k.value) == "str" for k in node.keywords):  # a hash key
                    found.append(f"{rel}:{node.lineno} json.{fn} with its own NaN rule")
            if fn in ("write_text_atomic", "write_text") and any(
                isinstance(sub, ast.Call) and name(sub.func) == "dumps" for arg in node.args for sub in ast.walk(arg)
            ):
                found.append(f"{rel}:{node.lineno} JSON text written by hand")
    assert not found, found


def test_write_json_writes_nan_as_null_and_numbers_as_they_are(tmp_path: Path) -> None:
    import json

    from marl_uav.files import json_text, write_json

    data = {
        "nan": float("nan"),
        "inf": [float("-inf")],
        "f32": np.float32(0.5),
        "i64": np.int64(3),
        "t": torch.tensor(2.0),
    }
    path = write_json(tmp_path / "sub" / "x.json", data)
    assert json.loads(path.read_text()) == {"nan": None, "inf": [None], "f32": 0.5, "i64": 3, "t": 2.0}
    assert path.read_text().endswith("}\n") and "NaN" not in path.read_text()
    assert json_text({"a": [1, 2]}, compact=True) == '{"a":[1,2]}\n'
    with pytest.raises(TypeError):
        write_json(path, {"bad": object()})
    assert json.loads(path.read_text())["i64"] == 3  # the failed write left the file as it was


def test_rewriting_the_committed_results_changes_no_byte() -> None:
    """The reports (`marl-uav report`: compact) and the bench figures (`marl-uav bench --json`)
    committed under docs/results are exactly what `write_json` writes of what they hold."""
    import json

    from marl_uav.files import json_text

    results = REPO / "docs" / "results"
    reports = [p for p in sorted(results.glob("*.json")) if '"groups":' in p.read_text()[:100_000]]
    assert reports
    for path in reports:
        text = path.read_text()
        if text.startswith("{\n"):  # written before the reports were compact: indented
            assert json_text(json.loads(text)) == text, path.name
        else:
            assert json_text(json.loads(text), compact=True) == text, path.name
    bench = results / "bench.json"
    assert json_text(json.loads(bench.read_text())) == bench.read_text()


def test_metrics_json_has_one_reader(tmp_path: Path) -> None:
    """`rundir.read_metrics`: {} for a run without the file, the training summary typed (null → NaN),
    a torn file a ConfigError naming it."""
    from marl_uav.files import write_json
    from marl_uav.schema import ConfigError
    from marl_uav.training.rundir import METRICS, read_metrics

    assert read_metrics(tmp_path).data == {} and not read_metrics(tmp_path).trained
    summary = {"trained": True, "episodes_per_s": float("nan"), "last100_reward": -1.5, "parameter_hash": "ab"}
    write_json(tmp_path / METRICS, {"training": summary, "evaluation": {"episodes": 4}})
    metrics = read_metrics(tmp_path)
    assert metrics.trained and np.isnan(metrics.episodes_per_s)
    assert metrics.last100 == {"last100_reward": -1.5} and metrics.data["evaluation"] == {"episodes": 4}
    (tmp_path / METRICS).write_text('{"training": {"trai')
    with pytest.raises(ConfigError, match=r"metrics.json: not a run.s metrics.json: not valid JSON"):
        read_metrics(tmp_path)
    (tmp_path / METRICS).write_text("[1, 2]")
    with pytest.raises(ConfigError, match="expected a JSON object at the top level"):
        read_metrics(tmp_path)


@pytest.mark.parametrize("critic_input", ["observation", "state"])
def test_the_memory_estimate_counts_the_fields_the_collector_records(critic_input: str) -> None:
    """The replay fields are declared once (`replay.Episodes`, shapes in their names): what the
    collector records, stamped by the trainer, is what `limits.estimated_bytes` counts an episode."""
    import dataclasses

    from agents.learned import Exploration
    from marl_uav.training.config import load_run_config
    from marl_uav.training.limits import estimated_bytes
    from marl_uav.training.trainer import Chunk, _Run, collect_chunk, with_fingerprint

    cfg = load_run_config(None, [*TINY_TRAIN, f"train.critic_input={critic_input}"])
    run = _Run(cfg)
    chunk = Chunk(e0=0, count=2, seeds=[3, 4], expl=Exploration(0.5, 0.5, 0.1), lam=0.0, actors=run.actors.frozen())
    stamped = with_fingerprint(collect_chunk(run, chunk)[0], 0, cfg)
    arrays = stamped.arrays()
    assert ("critic_obs_BNC" in arrays) == (critic_input == "state")
    assert all(a.dtype == np.float32 and a.shape[0] == 2 for a in arrays.values())
    floats = sum(a[0].size for a in arrays.values()) + (stamped.fingerprint_B1 is None)  # the estimate counts it
    optim = dataclasses.replace(cfg.train.optim, replay_episodes=cfg.train.optim.replay_episodes + 1)
    more = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, optim=optim))
    assert estimated_bytes(more) - estimated_bytes(cfg) == 4 * floats


def test_every_view_takes_the_one_env_source() -> None:
    """The source keywords are declared once (`EnvSource`): no view spells them in its signature,
    each takes them all through `**source`, and a misspelt one is a TypeError naming the view."""
    import inspect

    import marl_uav
    from agents.single_agent import SingleAgentEnv
    from marl_uav.envs.episode import SOURCE_KEYS, EpisodeViews

    pytest.importorskip("torchrl")
    from marl_uav.envs.torchrl_batched import CoInferenceTorchRLEnv

    assert SOURCE_KEYS == {"config_path", "overrides", "split", "table"}
    for view in (EpisodeViews, CoInferenceTorchRLEnv, SingleAgentEnv):
        params = inspect.signature(view.__init__).parameters
        assert not SOURCE_KEYS & set(params), view.__name__
        assert [p.name for p in params.values() if p.kind is p.VAR_KEYWORD] == ["source"], view.__name__
    makers = {  # view → (constructor, its world)
        "CoInferenceEnv": (marl_uav.env, lambda env: env.unwrapped.world),
        "CoInferenceParallelEnv": (marl_uav.parallel_env, lambda env: env.unwrapped.world),
        "CoInferenceJointEnv": (marl_uav.joint_env, lambda env: env.unwrapped.world),
        "CoInferenceTorchRLEnv": (lambda **kw: CoInferenceTorchRLEnv(num_envs=2, **kw), lambda env: env.world),
        "SingleAgentEnv": (lambda **kw: SingleAgentEnv("router", **kw), lambda env: env.ep.world),
    }
    for name, (make, world_of) in makers.items():
        world = world_of(make(overrides=["data.table=synthetic", "gds.count=3"], split="test"))
        assert (world.split, world.num_gds) == ("test", 3), name
        with pytest.raises(TypeError, match=rf"^{name}\(\) got an unexpected keyword argument 'overide'$"):
            make(overide=["gds.count=3"])
