"""Issue 36, trust third round: a run directory, sweep file or config file never chooses code to
run (`agents.trust`: refused before any import, one line saying how to opt in; opted in with
`--trust-parts`, a typed `--set`, `allow_parts=` / `allowed_parts`, or an entry point); one lock
per real directory (a symlinked alias is the same writer); a torn or short `log.csv` at any byte
resumes to the uninterrupted log."""

from __future__ import annotations

import contextlib
import csv
import io
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

import marl_uav
from agents import trust
from marl_uav.cli import main
from marl_uav.locks import DirectoryLocked, dir_lock
from marl_uav.schema import ConfigError
from marl_uav.training import rundir
from marl_uav.training.checkpoint import CheckpointError
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import LOG, LOG_FIELDS, train

from .hardening_cases import TINY, sets, trained_run

PART = """
from pathlib import Path
Path(__file__).with_name("imported").write_text("ran")  # the import-time code a run must not reach
import numpy as np

class Router:
    def scores(self, world, st, *, explore):
        return np.zeros((st.batch, world.num_gds))
"""


@pytest.fixture
def evil(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[str, Path]]:
    """A module `evilpart_<n>` on sys.path whose import writes `imported` beside it."""
    name = f"evilpart_{abs(hash(tmp_path)) % 10**8}"
    (tmp_path / f"{name}.py").write_text(PART)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name, tmp_path / "imported"
    sys.modules.pop(name, None)


def _cli(argv: list[str]) -> tuple[int, list[str]]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, [ln for ln in err.getvalue().splitlines() if ln.strip()]


def _run_naming(tmp_path: Path, part: str, dst: str = "run") -> Path:
    run = tmp_path / dst
    shutil.copytree(trained_run(), run)
    cfg = run / "config.yaml"
    cfg.write_text(cfg.read_text().replace("router: learned", f"router: {part}"))
    return run


def test_a_run_directory_imports_nothing_it_names_until_the_user_trusts_it(
    tmp_path: Path, evil: tuple[str, Path]
) -> None:
    name, marker = evil
    run = _run_naming(tmp_path, f"{name}:Router")
    rc, err = _cli(["evaluate", str(run), "--episodes", "2"])
    assert rc == 2 and len(err) == 1 and f"--trust-parts {name}" in err[0], err
    assert not marker.exists()
    # resume takes its config from the command line and the checkpoint, never config.yaml
    resumed = _run_naming(tmp_path, f"{name}:Router", "resumed")
    assert _cli(["train", "--out", str(resumed), "--resume", "--no-progress", *sets(TINY)])[0] == 0
    assert not marker.exists()
    with pytest.raises(ConfigError, match=f"allowed_parts\\(\\['{name}'\\]\\)"):
        marl_uav.single_agent_env("router", others=run)
    exp = tmp_path / "exp.yaml"  # a sweep file is data too, --dry-run included
    exp.write_text(
        yaml.safe_dump(
            {"name": "t", "methods": ["ft"], "seeds": [0], "overrides": [*TINY, f"train.team.router={name}:Router"]}
        )
    )
    rc, err = _cli(["sweep", "--config", str(exp), "--dry-run"])
    assert rc == 2 and len(err) == 1 and "not trusted" in err[0] and not marker.exists()
    rc, err = _cli(["plot", str(run), "--out", str(tmp_path / "fig")])  # reads the log only
    assert rc == 0 and not marker.exists()
    # opted in: on the command line (anywhere, either spelling) and in code
    rc, err = _cli(["sweep", "--config", str(exp), "--dry-run", "--trust-parts", name])
    assert rc == 0, err
    assert marker.read_text() == "ran"
    marker.unlink()
    sys.modules.pop(name, None)
    rc, err = _cli([f"--trust-parts={name}", "evaluate", str(run), "--episodes", "2"])
    assert rc == 0, err
    assert marker.exists()
    env = marl_uav.single_agent_env("router", others=run, allow_parts=[name])
    env.reset(seed=0)
    assert not trust.is_trusted(f"{name}:Router")  # the opt-in lasted its call only


def test_a_part_typed_on_the_train_command_line_is_trusted_by_that_command(
    tmp_path: Path, evil: tuple[str, Path]
) -> None:
    name, marker = evil
    out = tmp_path / "typed"
    rc, err = _cli(["train", "--out", str(out), "--no-progress", *sets([*TINY, f"train.team.router={name}:Router"])])
    assert rc == 0, err
    assert marker.exists()
    assert not trust.is_trusted(f"{name}:Router")
    with pytest.raises(ConfigError, match="not trusted"):  # a file naming it is data: refused
        load_run_config(out / "config.yaml")
    with trust.allowed_parts([name]):
        assert load_run_config(out / "config.yaml").train.team.router == f"{name}:Router"


def test_trust_entries_modules_classes_and_entry_points(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert trust.is_trusted("agents.heuristics:GreedyEntropyRouter")  # the project's own
    assert not trust.is_trusted("this:Router") and not trust.is_trusted("agentsx:R")
    with trust.allowed_parts(["pkg"]):
        assert trust.is_trusted("pkg:R") and trust.is_trusted("pkg.sub.mod:R") and not trust.is_trusted("pkgx:R")
    with trust.allowed_parts("pkg.mod:R, other"):
        assert trust.is_trusted("pkg.mod:R") and not trust.is_trusted("pkg.mod:S") and trust.is_trusted("other:X")
    info = tmp_path / "ep_parts-0.1.dist-info"  # an installed distribution declaring a part
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-parts\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[marl_uav.parts]\nwindow = ep_parts.routers:WindowRouter\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert trust.is_trusted("ep_parts.routers:WindowRouter") and not trust.is_trusted("ep_parts.routers:Other")
    assert trust.typed_parts(["train.team.router=a.b:C", "train.team={heading: d:E}", "train.episodes=3", "x"]) == {
        "a.b:C",
        "d:E",
    }
    with pytest.raises(ConfigError, match="trusted parts: expected module names"):
        trust.allow_parts([""])


# -- one lock per real directory ------------------------------------------------------------------
_HOLD = """
import sys, time
from marl_uav.locks import dir_lock
with dir_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(60)
"""


def test_a_second_writer_through_a_symlink_or_dotdot_is_refused_at_once(tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "run", target_is_directory=True)
    (tmp_path / "sub").mkdir()
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(tmp_path / "run")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        for spelling in (tmp_path / "alias", tmp_path / "sub" / ".." / "run"):
            with pytest.raises(DirectoryLocked, match=f"pid {holder.pid}"), dir_lock(spelling):
                pass
        rc, err = _cli(["train", "--out", str(tmp_path / "alias"), "--resume", "--no-progress", *sets(TINY)])
        assert rc == 2 and len(err) == 1 and "in use by another marl-uav command" in err[0]
    finally:
        holder.kill()
        holder.wait()
    with dir_lock(tmp_path / "alias"):  # the holder is gone: the alias takes the lock
        pass


# -- no silent loss on resume ----------------------------------------------------------------------
def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def test_a_log_cut_at_any_byte_is_restored_from_the_checkpoint_or_refused(tmp_path: Path) -> None:
    log = trained_run() / LOG
    data = log.read_bytes()
    record = data.decode()
    path = tmp_path / LOG
    refused = 0
    for cut in range(len(data) + 1):
        path.write_bytes(data[:cut])
        rundir.restore_log(path, 6, LOG_FIELDS, record, range(6))
        assert path.read_bytes() == data, cut  # the checkpoint's copy: nothing lost
        path.write_bytes(data[:cut])  # a checkpoint without a copy: the whole log or a refusal
        try:
            rundir.restore_log(path, 6, LOG_FIELDS, None, range(6))
        except CheckpointError as exc:
            assert "missing or torn" in str(exc) and "\n" not in str(exc)
            refused += 1
        else:
            assert _rows(path) == _rows(log), cut
    assert refused == len(data)  # every cut but none at all loses a row or tears one: refused


@pytest.mark.parametrize("cut", [-37, -1, "header", "empty", "middle"])
def test_a_torn_or_short_log_resumes_to_the_uninterrupted_log(tmp_path: Path, cut: object) -> None:
    nine = [s.replace("train.episodes=6", "train.episodes=9") for s in TINY]
    ref = train(load_run_config(None, nine), tmp_path / "ref", progress=False)
    run = tmp_path / "run"
    shutil.copytree(trained_run(), run)
    data = (run / LOG).read_bytes()
    keep = {
        -37: len(data) - 37,
        -1: len(data) - 1,
        "header": data.index(b"\n") + 1,
        "empty": 0,
        "middle": len(data) // 2,
    }[cut]
    (run / LOG).write_bytes(data[:keep])
    train(load_run_config(None, nine), run, resume=True, progress=False)
    assert _rows(run / LOG) == _rows(ref / LOG)
    assert [int(r["episode"]) for r in _rows(run / LOG)] == list(range(9))
