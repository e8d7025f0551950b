"""The hardening cases (issue 11), as tables: bad inputs to the env views and the sim API, bad
configs, bad files at the command line, and the commands that must leave nothing behind.

Each case runs and is classified as one of

* `clear`     a one-line error of the expected kind that names what was wrong (at the CLI: exit
              status 2, one line on stderr, no traceback), and nothing changed or was left behind;
* `rule`      accepted on purpose: a documented rule (the case says where it is documented);
* `traceback` an exception that is not the expected clear error (an escaped traceback at the CLI,
              a TypeError/IndexError/… from deep inside at the API);
* `silent`    bad input accepted without a word;
* `dirty`     the clear error came, but something changed (rewards, infos, sim state) or a file
              or directory was left behind.

`tests/test_hardening.py` asserts every case's expected class; `python -m tests.hardening_cases`
prints the counts (tried / clear / rule / traceback / silent / dirty), which
docs/results/hardening.md records before and after the fixes.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import io
import json
import os
import pickle
import tempfile
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tests.test_train_smoke import TINY  # the trainer tests' tiny run: 6 episodes, checkpoints at 3 and 6

SCEN = ["data.table=synthetic", "data.synthetic_samples=200", "gds.count=3", "offload.max_offload=2"]


def sets(overrides: list[str]) -> list[str]:
    out: list[str] = []
    for s in overrides:
        out += ["--set", s]
    return out


@dataclass(frozen=True)
class Case:
    cls: str
    """The case class (one test per class)."""
    name: str
    run: Callable[[Path], str]
    """Runs the case in a fresh temporary directory; returns its classification."""
    expect: str = "clear"
    """`clear` (a bad input) or `rule` (accepted by a documented rule)."""


# -- classification helpers --------------------------------------------------------------------
LAST: list[str] = [""]
"""The message of the last case's error (`python -m tests.hardening_cases -v` prints them)."""


def _one_line(msg: str) -> bool:
    return bool(msg.strip()) and "\n" not in msg.strip() and "Traceback" not in msg


def api_call(fn: Callable[[], Any], errors: tuple[type[BaseException], ...] = (ValueError,)) -> str:
    """clear if fn raises one of `errors` with a one-line message; silent if it returns."""
    try:
        fn()
    except errors as exc:
        LAST[0] = str(exc)
        return "clear" if _one_line(str(exc)) else "traceback"
    except Exception:  # noqa: BLE001 - any other exception is what the probe counts
        return "traceback"
    return "silent"


def accepted(fn: Callable[[], Any]) -> str:
    """For documented rules: `rule` if accepted, else what happened."""
    out = api_call(fn)
    return "rule" if out == "silent" else out


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def cli(argv: list[str], root: Path, *, keep: set[str] | None = None) -> str:
    """Run `marl-uav ARGV` in-process: clear iff exit 2, one stderr line, no traceback, and no
    file or directory under `root` that was not there before (apart from `keep`)."""
    from marl_uav.cli import main

    before = tree(root)
    err = io.StringIO()
    out = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            rc = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        rc = exc.code if isinstance(exc.code, int) else 1
        if rc == 2:
            return "clear"
        return "traceback"
    except BaseException:  # noqa: BLE001 - an escaped exception is a traceback for the user
        return "traceback"
    if rc == 0:
        return "silent"
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip() and not ln.startswith("warning:")]
    LAST[0] = " | ".join(lines)
    if rc != 2 or len(lines) != 1 or "Traceback" in err.getvalue():
        return "traceback"
    left = tree(root) - before - (keep or set())
    return "dirty" if left else "clear"


# -- env views ---------------------------------------------------------------------------------
def _snap(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return ("nd", x.dtype.str, x.shape, x.tobytes())
    if isinstance(x, dict):
        return {k: _snap(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_snap(v) for v in x]
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _snap(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, float):
        return ("f", x.hex())
    return copy.deepcopy(x)


def aec_snapshot(env: Any) -> Any:
    u = env.unwrapped
    keys = (
        "rewards",
        "_cumulative_rewards",
        "terminations",
        "truncations",
        "infos",
        "agent_selection",
        "_selected",
        "_ratio_idx",
        "_queue",
        "_qi",
        "_last_turn",
        "_rewarded",
        "_finished",
    )
    return _snap({k: getattr(u, k) for k in keys} | {"sim": u.sim_state, "obs": [u.observe(a) for a in u.agents]})


def _aec_at(agent: str, box: bool = False, *, after_reward: bool = True) -> Any:
    """An AEC env where it is `agent`'s turn, after at least one slot with a nonzero reward."""
    import marl_uav

    env = marl_uav.raw_env(overrides=SCEN, box_actions=box)
    env.reset(seed=0)
    slots = 0
    while True:
        a = env.agent_selection
        if a == agent and (slots >= 2 or not after_reward) and any(env._cumulative_rewards.values()):
            return env
        if a == "uav":
            env.step(np.array([1.0], np.float32))
            slots += 1
        elif a == "router":
            env.step(np.array([0.9, 0.8, 0.1], np.float32))  # selects GDs 0 and 1
        else:
            env.step(env.action_space(a).sample())


def rejects(step: Callable[[], Any], snapshot: Callable[[], Any]) -> str:
    """clear if `step` raises a clear ValueError and `snapshot()` is bit-identical afterwards."""
    before = snapshot()
    out = api_call(step)
    return "dirty" if out == "clear" and snapshot() != before else out


def aec_bad(agent: str, action: Any, box: bool = False) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        env = _aec_at(agent, box)
        return rejects(lambda: env.step(action), lambda: aec_snapshot(env))

    return run


def par_snapshot(env: Any) -> Any:
    return _snap({"sim": env.sim_state, "last": env._last_turn, "agents": list(env.agents), "info": env._ep.info})


def _par_at_decision() -> Any:
    import marl_uav

    env = marl_uav.parallel_env(overrides=SCEN)
    env.reset(seed=0)
    while not env._ep.is_decision() or env._ep.slot == 0:
        env.step({a: _good_par(env, a) for a in env.agents})
    return env


def _good_par(env: Any, a: str) -> Any:
    if a == "uav":
        return np.array([1.0], np.float32)
    if a == "router":
        return np.array([0.9, 0.8, 0.1], np.float32)
    return 1


def par_bad(agent: str, action: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        env = _par_at_decision()
        acts = {a: _good_par(env, a) for a in env.agents}
        acts[agent] = action
        return rejects(lambda: env.step(acts), lambda: par_snapshot(env))

    return run


def _joint_at_decision() -> Any:
    import marl_uav

    env = marl_uav.joint_env(overrides=SCEN)
    env.reset(seed=0)
    a = np.concatenate([[1.0], [0.9, 0.8, 0.1], [0.5, 0.5, 0.5]]).astype(np.float32)
    while not env._ep.is_decision() or env._ep.slot == 0:
        env.step(a)
    return env, a


def joint_bad(i: int | None, value: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        env, a = _joint_at_decision()
        if i is None:
            act = value
        else:
            act = a.astype(object if isinstance(value, (str, complex)) else np.float64)
            act[i] = value
        return rejects(
            lambda: env.step(act),
            lambda: _snap({"sim": env.sim_state, "info": env._ep.info, "rng": env.np_random.bit_generator.state}),
        )

    return run


def reset_bad(view: str, seed: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        import marl_uav

        make = {"aec": marl_uav.raw_env, "parallel": marl_uav.parallel_env, "joint": marl_uav.joint_env}[view]
        env = make(overrides=SCEN)
        env.reset(seed=0)
        return rejects(lambda: env.reset(seed=seed), lambda: _snap(env.sim_state))

    return run


def reset_good(view: str, seed: Any) -> Callable[[Path], str]:
    """A seed every view accepts (numpy integers): `rule` when accepted."""

    def run(_: Path) -> str:
        import marl_uav

        make = {"aec": marl_uav.raw_env, "parallel": marl_uav.parallel_env, "joint": marl_uav.joint_env}[view]
        env = make(overrides=SCEN)
        return accepted(lambda: env.reset(seed=seed))

    return run


def _env_cases() -> list[Case]:
    f32 = np.float32
    c: list[Case] = []
    aec = [
        ("uav", np.array([np.nan], f32)),
        ("uav", np.array([np.inf], f32)),
        ("uav", np.array([3.5], f32)),
        ("uav", np.zeros(2, f32)),
        ("uav", None),
        ("uav", "0.1"),
        ("uav", np.array([True])),
        ("uav", np.array([0.1 + 0j])),
        ("uav", [0.1, 0.2]),
        ("router", np.array([0.1, np.nan, 0.3], f32)),
        ("router", np.zeros(4, f32)),
        ("router", None),
        ("router", np.array(["0.5", "0.1", "0.2"])),
        ("router", np.array([0.1 + 1j, 0.2, 0.3])),
        ("expert_0", 4),
        ("expert_0", -1),
        ("expert_0", 1.5),
        ("expert_0", True),
        ("expert_0", None),
        ("expert_0", "1"),
    ]
    for agent, action in aec:
        c.append(Case("env_action", f"aec {agent} {action!r}", aec_bad(agent, action)))
    for action in (np.array([1.5], f32), np.array([np.nan], f32), np.array([True]), np.zeros(2, f32)):
        c.append(Case("env_action", f"aec box expert_0 {action!r}", aec_bad("expert_0", action, box=True)))
    par = [
        ("uav", np.array([np.nan], f32)),
        ("uav", np.array([9.0], f32)),
        ("uav", None),
        ("uav", np.array([True])),
        ("router", np.array([np.nan, 0, 0], f32)),
        ("router", np.zeros(2, f32)),
        ("expert_0", 7),
        ("expert_1", 2.5),
        ("expert_0", None),
    ]
    for agent, action in par:
        c.append(Case("env_action", f"parallel {agent} {action!r}", par_bad(agent, action)))
    for i, v in ((0, np.nan), (0, 4.0), (1, np.nan), (2, -1.1), (5, 1.5), (6, np.inf)):  # the joint box is [-1, 1]
        c.append(Case("env_action", f"joint entry {i} = {v}", joint_bad(i, v)))
    for v in (np.zeros(3, f32), None, np.array(["a"] * 7)):
        c.append(Case("env_action", f"joint action {v!r}", joint_bad(None, v)))
    for view in ("aec", "parallel", "joint"):
        for seed in (-1, 1.7, True, "3", np.float64(2.0), [1]):
            c.append(Case("env_reset", f"{view} reset(seed={seed!r})", reset_bad(view, seed)))
        for seed in (np.int64(5), 2**64):  # the seed rule: any non-negative integer
            c.append(Case("env_reset", f"{view} reset(seed={seed!r})", reset_good(view, seed), "rule"))
    return c


# -- sim API -----------------------------------------------------------------------------------
def _world() -> Any:
    from marl_uav.config import load_scenario
    from marl_uav.sim import World

    return World.build(load_scenario(None, SCEN))


def sim_reset(seeds: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        from marl_uav.sim import reset

        w = _world()
        return api_call(lambda: reset(w, seeds))

    return run


def sim_decide(sel: Any, idx: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        from marl_uav.sim import advance, decide, reset

        w = _world()
        st = reset(w, [0])
        while not w.schedule.is_decision(st.slot):
            advance(w, st, np.zeros(1))
        return rejects(lambda: decide(w, st, sel, idx), lambda: _snap(st))

    return run


def sim_advance(theta: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        from marl_uav.sim import advance, reset

        w = _world()
        st = reset(w, [0])
        advance(w, st, np.zeros(1))
        return rejects(lambda: advance(w, st, theta), lambda: _snap(st))

    return run


def sim_skip_decide(_: Path) -> str:
    """Advancing a decision slot without `decide`: the documented rule is ξ = 0 (no offload)."""
    from marl_uav.sim import advance, reset

    w = _world()
    st = reset(w, [0])

    def go() -> None:
        for _ in range(w.num_slots):
            advance(w, st, np.zeros(1))

    return accepted(go)


def _sim_cases() -> list[Case]:
    c = [Case("sim", f"sim.reset seeds={s!r}", sim_reset(s)) for s in ([1.7], [True], ["3"], [-1], [np.nan], [])]
    for s in ([np.int64(3)], [2**64]):
        c.append(Case("sim", f"sim.reset seeds={s!r}", sim_reset_ok(s), "rule"))
    t, f = True, False
    for sel, idx, what in (
        ([[0.9, 0.1, 0.0]], [[1, 0, 0]], "float selection"),
        ([[1, 0, 0]], [[1, 0, 0]], "integer selection"),
        ([[t, f, f]], [[1.5, 0, 0]], "float ratio index"),
        ([[t, f, f]], [[t, f, f]], "bool ratio index"),
        ([[t, f, f]], [[9, 0, 0]], "ratio index out of range"),
        ([[t, t, t]], [[1, 1, 1]], "more than U"),
        ([[t, f]], [[1, 0]], "wrong shape"),
        ([[t, f, f]], [["1", 0, 0]], "string ratio index"),
    ):
        c.append(Case("sim", f"sim.decide {what}", sim_decide(np.array(sel), np.array(idx))))
    for theta, what in (
        (np.array([np.nan]), "NaN"),
        (np.zeros(2), "shape"),
        (np.array([True]), "bool"),
        (np.array(["0.1"]), "string"),
        (np.array([0.1 + 1j]), "complex"),
    ):
        c.append(Case("sim", f"sim.advance heading {what}", sim_advance(theta)))
    c.append(Case("sim", "sim.advance a decision slot without decide", sim_skip_decide, "rule"))
    return c


def sim_reset_ok(seeds: list[Any]) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        from marl_uav.sim import reset

        w = _world()
        return accepted(lambda: reset(w, seeds))

    return run


# -- configs -----------------------------------------------------------------------------------
def _float_fields(cls: Any, pre: str = "") -> Iterator[tuple[str, Any, Any]]:
    hints = typing.get_type_hints(cls)
    default = cls()
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from _float_fields(tp, pre + f.name + ".")
        elif "float" in str(tp):
            yield pre + f.name, tp, getattr(default, f.name)


def _nan_value(tp: Any, default: Any, bad: str) -> str:
    """A YAML value of type `tp` with one non-finite float in it."""
    if tp is float or str(tp) in ("float | None", "typing.Optional[float]"):
        return bad
    if isinstance(default, tuple) and default and isinstance(default[0], tuple):
        inner = list(default[0])
        return json.dumps([[bad if i == 0 else v for i, v in enumerate(inner)]]).replace(f'"{bad}"', bad)
    if isinstance(default, tuple) and default:
        return "[" + ", ".join(bad if i == 0 else repr(float(v)) for i, v in enumerate(default)) + "]"
    return f"[[{bad}, 0.0]]"  # an empty tuple of points (waypoints / gds.positions)


def config_nan(loader: str, key: str, value: str, prefix: str = "") -> Callable[[Path], str]:
    def run(_: Path) -> str:
        from marl_uav.schema import ConfigError

        extra = []
        if key.startswith("scenario.path.waypoints") or key == "path.waypoints":
            extra = [f"{prefix}path.kind=waypoints"]
        if key.endswith("gds.positions"):
            extra = [f"{prefix}gds.count=1", f"{prefix}offload.max_offload=1"]
        ov = [*extra, f"{key}={value}"]
        if loader == "run":
            from marl_uav.training.config import load_run_config

            return api_call(lambda: load_run_config(None, ov), (ConfigError,))
        from marl_uav.inference.config import load_prepare_config

        return api_call(lambda: load_prepare_config(None, ov), (ConfigError,))

    return run


def yaml_file(content: bytes, loader: str = "run") -> Callable[[Path], str]:
    def run(tmp: Path) -> str:
        from marl_uav.schema import ConfigError

        p = tmp / "bad.yaml"
        p.write_bytes(content)
        if loader == "run":
            from marl_uav.training.config import load_run_config

            return api_call(lambda: load_run_config(p, []), (ConfigError,))
        from marl_uav.config import load_scenario

        return api_call(lambda: load_scenario(p, []), (ConfigError,))

    return run


def config_set(overrides: list[str]) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        from marl_uav.schema import ConfigError
        from marl_uav.training.config import load_run_config

        return api_call(lambda: load_run_config(None, overrides), (ConfigError,))

    return run


def _config_cases() -> list[Case]:
    from marl_uav.inference.config import PrepareConfig
    from marl_uav.training.config import RunConfig

    c: list[Case] = []
    for key, tp, default in _float_fields(RunConfig):
        for bad in (".nan", ".inf"):
            c.append(Case("config_finite", f"run {key}={bad}", config_nan("run", key, _nan_value(tp, default, bad))))
    for key, tp, default in _float_fields(PrepareConfig):
        for bad in (".nan", "-.inf"):
            c.append(
                Case("config_finite", f"prepare {key}={bad}", config_nan("prepare", key, _nan_value(tp, default, bad)))
            )
    for data, what in (
        (b"scenario: {seed: [1, 2\n", "malformed YAML"),
        (b"train:\n  episodes: 5\n\tseed: 1\n", "tab indentation"),
        (b"\xff\xfe\x00 not utf-8", "non-UTF-8 bytes"),
        (b"- a\n- b\n", "a list at the top level"),
        (b"train: {episodes: 5, episodes: 6}\n", "duplicate key"),
        (b"train: {episodes: 5}\ntrain: {seed: 1}\n", "duplicate section"),
        (b"train: {bogus: 1}\n", "unknown key"),
        (b"train: !!python/object:os.system {}\n", "a python tag"),
    ):
        c.append(Case("config_file", f"run config: {what}", yaml_file(data)))
    c.append(Case("config_file", "scenario config: a directory", lambda p: yaml_dir(p)))
    for ov in (
        ["scenario.seed=-1"],
        ["train.seed=-1"],
        ["eval.seed=-1"],
        ["train.seed=1.5"],
        ["train.episodes=-3"],
        ["train.seed=2**70"],
        ["train.threads=-1"],
        ["train.lr_actor=-0.1"],
        ["train.gamma=1.5"],
        ["scenario.gds.count=0"],
        ["eval.episodes=0"],
        ["run.methods=[]"],
        ["train.lr_critic=abc"],
    ):
        c.append(Case("config_value", f"run {' '.join(ov)}", config_set(ov)))
    c.append(Case("config_value", "waypoint route twice the flyable distance", route_too_long, "rule"))
    return c


def yaml_dir(tmp: Path) -> str:
    from marl_uav.config import load_scenario
    from marl_uav.schema import ConfigError

    (tmp / "d.yaml").mkdir()
    return api_call(lambda: load_scenario(tmp / "d.yaml", []), (ConfigError,))


def route_too_long(_: Path) -> str:
    from marl_uav.config import load_scenario

    ov = ["path.kind=waypoints", "path.waypoints=[[0,1500],[1500,1500],[1500,0]]"]
    return accepted(lambda: load_scenario(None, ov))


# -- tables, checkpoints and files at the command line -------------------------------------------
def _save_table(path: Path, **change: Any) -> Path:
    """The synthetic table as an .npz, with entries replaced (`None` drops one)."""
    from marl_uav.logits.synthetic import synthetic_table

    t = synthetic_table(samples_per_split=200)
    t.save(path)
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    for k, v in change.items():
        k = k.replace("__", "/")
        if v is None:
            data.pop(k, None)
        else:
            data[k] = v
    np.savez(path, **data)
    return path


def _small_split(name: str, n: int) -> dict[str, Any]:
    from marl_uav.logits.synthetic import synthetic_table

    s = synthetic_table(samples_per_split=200).split(name)
    return {
        f"{name}__labels": s.labels_S[:n].astype(np.int16),
        f"{name}__p_local": s.p_local_SC[:n].astype(np.float16),
        f"{name}__p_uav": s.p_uav_SRC[:n].astype(np.float16),
    }


def table_cli(change: dict[str, Any], command: str = "table") -> Callable[[Path], str]:
    def run(tmp: Path) -> str:
        path = _save_table(tmp / "t.npz", **change)
        if command == "table":
            return cli(["table", str(path)], tmp)
        ov = [s.replace("scenario.data.table=synthetic", f"scenario.data.table={path}") for s in TINY]
        return cli(["train", "--out", str(tmp / "run"), "--no-progress", *sets(ov)], tmp)

    return run


def not_npz(tmp: Path) -> str:
    (tmp / "t.npz").write_bytes(b"PK\x03\x04 truncated")
    return cli(["table", str(tmp / "t.npz")], tmp)


_TRAINED: dict[str, Path] = {}


def trained_run(kind: str = "plain") -> Path:
    """A tiny finished run (trained once per process), copied by the cases that damage it."""
    if kind not in _TRAINED:
        import atexit
        import shutil

        from marl_uav.training.config import load_run_config
        from marl_uav.training.trainer import train

        root = Path(tempfile.mkdtemp(prefix="hardening-run-"))
        atexit.register(shutil.rmtree, root, ignore_errors=True)
        train(load_run_config(None, TINY), root / "run", progress=False)
        _TRAINED[kind] = root / "run"
    return _TRAINED[kind]


def _copy_run(tmp: Path) -> Path:
    import shutil

    dst = tmp / "run"
    shutil.copytree(trained_run(), dst)
    return dst


class _Evil:
    def __reduce__(self) -> tuple[Any, ...]:
        return (os.system, ("echo pwned",))


def damage(name: str, how: str) -> Callable[[Path], None]:
    def apply(run: Path) -> None:
        if name == "checkpoint.pt":  # no previous checkpoint to fall back to
            (run / "checkpoint.prev.pt").unlink(missing_ok=True)
        p = run / name
        if how == "truncate":
            p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
        elif how == "empty":
            p.write_bytes(b"")
        elif how == "malicious":
            p.write_bytes(pickle.dumps(_Evil()))
        elif how == "malicious_zip":
            import torch

            torch.save({"x": _Evil()}, p)
        elif how == "garbage":
            p.write_bytes(os.urandom(256))
        elif how == "wrong_dict":
            import torch

            torch.save({"format_version": 1}, p)
        elif how == "remove":
            p.unlink()
        elif how == "directory":
            p.unlink()
            p.mkdir()

    return apply


def run_dir_cli(command: str, apply: Callable[[Path], None], expect_rc0: bool = False) -> Callable[[Path], str]:
    def run(tmp: Path) -> str:
        rd = _copy_run(tmp)
        apply(rd)
        if command == "evaluate":
            argv = ["evaluate", str(rd), "--episodes", "2"]
        else:
            ov = [s.replace("train.episodes=6", "train.episodes=9") for s in TINY]
            argv = ["train", "--out", str(rd), "--resume", "--no-progress", *sets(ov)]
        return cli(argv, tmp)

    return run


def train_cli(extra: list[str], out: str = "run", setup: Callable[[Path], None] | None = None) -> Callable[[Path], str]:
    def run(tmp: Path) -> str:
        if setup is not None:
            setup(tmp)
        return cli(["train", "--out", str(tmp / out), "--no-progress", *sets([*TINY, *extra])], tmp)

    return run


def _file_cases() -> list[Case]:
    from marl_uav.logits.synthetic import synthetic_table

    t = synthetic_table(samples_per_split=200)
    c = [
        Case("table", "table: provenance not JSON", table_cli({"provenance": np.asarray("{not json")})),
        Case("table", "table: provenance a JSON list", table_cli({"provenance": np.asarray("[1, 2]")})),
        Case("table", "table: ratios 2-D", table_cli({"ratios": np.asarray([[0.2, 0.4, 0.55]])})),
        Case("table", "table: ratios strings", table_cli({"ratios": np.asarray(["a", "b", "c"])})),
        Case("table", "table: no ratios", table_cli({"ratios": None})),
        Case("table", "table: split without p_uav", table_cli({"test__p_uav": None})),
        Case("table", "table: labels 2-D", table_cli({"test__labels": t.split("test").labels_S[:, None]})),
        Case(
            "table",
            "table: 0 samples in every split",
            table_cli({k: v for n in ("drl_train", "val", "test") for k, v in _small_split(n, 0).items()}),
        ),
        Case("table", "table: not a zip", lambda p: not_npz(p)),
        Case(
            "table",
            "table: a pickled object array (malicious)",
            table_cli({"test__labels": np.array([_Evil()] * 200, dtype=object)}),
        ),
        Case(
            "table",
            "table: NaN probabilities",
            table_cli({"val__p_local": np.full_like(t.split("val").p_local_SC, np.nan, dtype=np.float16)}),
        ),
        Case("table", "table: a directory", lambda p: (p / "d.npz").mkdir() or cli(["table", str(p / "d.npz")], p)),
        Case("table", "train: table split with fewer samples than K", table_cli(_small_split("drl_train", 2), "train")),
        Case(
            "table",
            "train: table without a test split",
            table_cli({"test__labels": None, "test__p_local": None, "test__p_uav": None}, "train"),
        ),
        Case("table", "train: K larger than the test split", table_cli(_small_split("test", 2), "train")),
        Case("table", "train: table path missing", train_cli(["scenario.data.table=/nonexistent/t.npz"])),
    ]
    for name in ("checkpoint.pt", "policy.pt"):
        for how in ("truncate", "empty", "malicious", "malicious_zip", "garbage", "wrong_dict", "directory"):
            cmd = "train" if name == "checkpoint.pt" else "evaluate"
            c.append(Case("checkpoint", f"{cmd}: {name} {how}", run_dir_cli(cmd, damage(name, how))))
    c.append(
        Case(
            "checkpoint",
            "train: truncated checkpoint.pt, good previous: resumes from it",
            lambda p: _fallback(p),
            "rule",
        )
    )
    for name, how in (("config.yaml", "remove"), ("config.yaml", "truncate"), ("metrics.json", "truncate")):
        c.append(Case("checkpoint", f"evaluate: {name} {how}", run_dir_cli("evaluate", damage(name, how))))
    c.append(Case("checkpoint", "evaluate: not a run directory", lambda p: cli(["evaluate", str(p)], p)))
    c.append(Case("checkpoint", "evaluate: a file", lambda p: cli(["evaluate", str(_file(p))], p)))
    c.append(Case("checkpoint", "train: finished run without --resume", lambda p: _no_resume(p)))
    c += [
        Case("filesystem", "train --out is a file", train_cli([], "f", _file)),
        Case("filesystem", "train --out under a file", train_cli([], "f/run", _file)),
        Case("filesystem", "train --out a non-empty directory that is no run", train_cli([], "d", _full_dir)),
        Case(
            "filesystem",
            "run --out is a file",
            lambda p: cli(["run", "--out", str(_file(p)), "--no-progress", *sets(TINY)], p),
        ),
        Case(
            "filesystem",
            "train --config missing",
            lambda p: cli(["train", "--config", str(p / "no.yaml"), "--out", str(p / "r")], p),
        ),
        Case(
            "filesystem",
            "sweep --config missing",
            lambda p: cli(["sweep", "--config", str(p / "no.yaml"), "--out", str(p / "s")], p),
        ),
        Case("filesystem", "prepare --out is a directory", lambda p: _prepare_out_dir(p)),
        Case("filesystem", "table: missing file", lambda p: cli(["table", str(p / "none.npz")], p)),
    ]
    return c


def _fallback(tmp: Path) -> str:
    """A truncated latest checkpoint beside a good previous one: `train --resume` falls back to
    it (documented in docs/training.md) and says so on stderr — `rule` when that happens."""
    rd = _copy_run(tmp)
    if not (rd / "checkpoint.prev.pt").is_file():
        return "silent"  # before the fix there was no previous checkpoint: nothing to fall back to
    p = rd / "checkpoint.pt"
    p.write_bytes(p.read_bytes()[:100])
    ov = [s.replace("train.episodes=6", "train.episodes=9") for s in TINY]
    out = cli(["train", "--out", str(rd), "--resume", "--no-progress", *sets(ov)], tmp)
    return "rule" if out == "silent" else out


def _file(tmp: Path) -> Path:
    (tmp / "f").write_text("x")
    return tmp / "f"


def _full_dir(tmp: Path) -> None:
    (tmp / "d").mkdir()
    (tmp / "d" / "notes.txt").write_text("mine")


def _no_resume(tmp: Path) -> str:
    rd = _copy_run(tmp)
    return cli(["train", "--out", str(rd), "--no-progress", *sets(TINY)], tmp)


def _toy_data(tmp: Path) -> Path:
    from tests.test_inference_prepare import write_toy_fashion_mnist

    return write_toy_fashion_mnist(tmp / "fm")


PREPARE_TINY = [
    "classifier_train_size=120",
    "drl_train_size=40",
    "val_size=20",
    "test_size=20",
    "widths=[8,8,8,8]",
    "epochs_full=1",
    "epochs_uav=1",
    "epochs_local=1",
    "batch_size=32",
    "threads=1",
    "device=cpu",
]


def _prepare_out_dir(tmp: Path) -> str:
    data = _toy_data(tmp)
    (tmp / "out.npz").mkdir()
    argv = ["prepare", "--data-dir", str(data), "--out", str(tmp / "out.npz"), "--no-progress", *sets(PREPARE_TINY)]
    return cli(argv, tmp)


# -- commands that fail must leave nothing behind -------------------------------------------------
def _sweep_file(tmp: Path, overrides: list[str]) -> Path:
    import yaml

    exp = {"name": "t", "methods": ["ft"], "seeds": [0], "overrides": [*TINY, *overrides]}
    p = tmp / "exp.yaml"
    p.write_text(yaml.safe_dump(exp))
    return p


def _debris_cases() -> list[Case]:
    missing = "scenario.data.table=/nonexistent/t.npz"
    return [
        Case("debris", "train: missing table", train_cli([missing])),
        Case("debris", "train: missing table, --out under new directories", train_cli([missing], "new/deep/run")),
        Case(
            "debris",
            "train: NaN loss before the first checkpoint, --out under a new directory",
            lambda p: _nan_before_checkpoint(p),
        ),
        Case("debris", "train: lagrange_lr=.nan", train_cli(["train.constraint=lagrangian", "train.lagrange_lr=.nan"])),
        Case("debris", "train: lr_critic=.inf", train_cli(["train.lr_critic=.inf"])),
        Case("debris", "train: heading_noise_var0=.inf", train_cli(["train.heading_noise_var0=.inf"])),
        Case("debris", "train: temperature_floor=.nan", train_cli(["train.temperature_floor=.nan"])),
        Case("debris", "train: K larger than the test split", table_cli(_small_split("test", 2), "train")),
        Case(
            "debris",
            "run: missing table",
            lambda p: cli(["run", "--out", str(p / "r"), "--no-progress", *sets([*TINY, missing])], p),
        ),
        Case("debris", "run: NaN critic loss, --out under a new directory", lambda p: _nan_run(p)),
        Case("debris", "run: a method fails at evaluation", lambda p: _run_eval_fails(p)),
        Case(
            "debris",
            "sweep: missing table",
            lambda p: cli(
                ["sweep", "--config", str(_sweep_file(p, [missing])), "--out", str(p / "s"), "--no-progress"],
                p,
                keep={"exp.yaml"},
            ),
        ),
        Case("debris", "sweep: a run's test split too small", lambda p: _sweep_small_test(p)),
        Case(
            "debris",
            "prepare: missing data dir",
            lambda p: cli(["prepare", "--data-dir", str(p / "none"), "--out", str(p / "t.npz")], p),
        ),
        Case("debris", "prepare: fails after training (out is a directory)", lambda p: _prepare_out_dir(p)),
        Case("debris", "evaluate: truncated policy", run_dir_cli("evaluate", damage("policy.pt", "truncate"))),
    ]


@contextlib.contextmanager
def _nan_critic_loss() -> Iterator[None]:
    """Every learner update reports a NaN critic loss (as a diverging critic would, at once)."""
    from marl_uav.hdrl.learner import Learner

    original = Learner.update

    def nan_loss(self: Any, *args: Any, **kwargs: Any) -> Any:
        stats = original(self, *args, **kwargs)
        return type(stats)(**{**stats.as_dict(), "critic_loss": float("nan")})

    Learner.update = nan_loss  # type: ignore[method-assign]
    try:
        yield
    finally:
        Learner.update = original  # type: ignore[method-assign]


def _nan_before_checkpoint(tmp: Path) -> str:
    with _nan_critic_loss():
        return cli(["train", "--out", str(tmp / "new" / "run"), "--no-progress", *sets(TINY)], tmp)


def _nan_run(tmp: Path) -> str:
    with _nan_critic_loss():
        return cli(["run", "--out", str(tmp / "new" / "r"), "--no-progress", *sets(TINY)], tmp)


def _run_eval_fails(tmp: Path) -> str:
    path = _save_table(tmp / "t.npz", **_small_split("test", 2))
    ov = [s.replace("scenario.data.table=synthetic", f"scenario.data.table={path}") for s in TINY]
    return cli(["run", "--out", str(tmp / "r"), "--no-progress", *sets(ov)], tmp, keep={"t.npz"})


def _sweep_small_test(tmp: Path) -> str:
    path = _save_table(tmp / "t.npz", **_small_split("test", 2))
    exp = _sweep_file(tmp, [f"scenario.data.table={path}"])
    return cli(
        ["sweep", "--config", str(exp), "--out", str(tmp / "s"), "--no-progress"], tmp, keep={"t.npz", "exp.yaml"}
    )


def _arg_cases() -> list[Case]:
    def evaluate(*extra: str) -> Callable[[Path], str]:
        return lambda p: cli(["evaluate", str(_copy_run(p)), *extra], p, keep=set(tree(trained_run())) | {"run"})

    def out(p: Path) -> list[str]:
        return ["--out", str(p / "r"), "--no-progress"]

    return [
        Case("cli_args", "--set value is bad YAML", lambda p: cli(["train", *out(p), "--set", "train.seed=[1"], p)),
        Case("cli_args", "--set without =", lambda p: cli(["train", *out(p), "--set", "train.seed"], p)),
        Case("cli_args", "--set into a value", lambda p: cli(["train", *out(p), "--set", "train.seed.x=1"], p)),
        Case("cli_args", "--config is a directory", lambda p: cli(["train", *out(p), "--config", str(p)], p)),
        Case("cli_args", "evaluate --episodes 0", evaluate("--episodes", "0")),
        Case("cli_args", "evaluate --episodes -2", evaluate("--episodes", "-2")),
        Case(
            "cli_args",
            "sweep --workers 0",
            lambda p: cli(
                ["sweep", "--config", str(_sweep_file(p, [])), "--workers", "0", "--out", str(p / "s")],
                p,
                keep={"exp.yaml"},
            ),
        ),
        Case("cli_args", "probe-ratios: not a work dir", lambda p: cli(["probe-ratios", str(p)], p)),
        Case("cli_args", "probe-ratios --grid letters", lambda p: cli(["probe-ratios", str(p), "--grid", "a,b"], p)),
        Case("cli_args", "scenario --set seed=-1", lambda p: cli(["scenario", "--set", "seed=-1"], p)),
        Case(
            "cli_args",
            "scenario --set flight.speed_mps=.inf",
            lambda p: cli(["scenario", "--set", "flight.speed_mps=.inf"], p),
        ),
    ]


# -- issue 23: the second round -------------------------------------------------------------------
SUB_TIMEOUT_S = 240
"""A child that has neither failed nor finished by then is killed and counted a traceback: a
bad size must be refused at once, not tried."""


def cli_sub(
    argv: list[str], root: Path, *, keep: set[str] | None = None, mem_gb: int = 8, file_bytes: int | None = None
) -> str:
    """`cli`, but in a child process (address space capped at `mem_gb`; files at `file_bytes`, as
    `ulimit -f` does): for inputs that crashed the interpreter (a segfault) or tried to allocate
    the machine, a full disk, and to see torch's warnings on the real stderr. Same classification
    as `cli`."""
    import resource
    import subprocess
    import sys

    def cap() -> None:
        lim = mem_gb * 2**30
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
        if file_bytes is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (file_bytes, file_bytes))

    before = tree(root)
    try:
        p = subprocess.run(
            [sys.executable, "-m", "marl_uav.cli", *argv],
            cwd=root,
            capture_output=True,
            text=True,
            preexec_fn=cap,
            timeout=SUB_TIMEOUT_S,
            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
        )
    except subprocess.TimeoutExpired:
        LAST[0] = f"no answer within {SUB_TIMEOUT_S} s (killed)"
        return "traceback"
    lines = [ln for ln in p.stderr.splitlines() if ln.strip() and not ln.startswith("warning:")]
    LAST[0] = " | ".join(lines)[:300]
    if p.returncode == 0:
        return "silent"
    if p.returncode != 2 or len(lines) != 1 or "Traceback" in p.stderr:
        return "traceback"
    return "dirty" if tree(root) - before - (keep or set()) else "clear"


DERIVED = [
    ["channel.tx_power_dbm=1e4"],
    ["channel.noise_dbm=-1e4"],
    ["flight.altitude_m=1e200"],
    ["area.x_min=-1e308", "area.x_max=1e308"],
    ["channel.model=log_distance", "channel.ref_distance_m=1e300"],
    ["reward.deviation_weight=1e308"],
    ["channel.tx_power_dbm=-1e4"],
    ["channel.model=log_distance", "channel.path_loss_exponent=1000"],
    ["gds.count=1", "offload.max_offload=1", "gds.positions=[[0,0]]", "flight.altitude_m=0"],
    [
        "gds.count=1",
        "offload.max_offload=1",
        "gds.positions=[[0,0]]",
        "flight.altitude_m=0",
        "channel.model=al_hourani",
    ],
    # neighbours: the same fields, other values and models
    ["channel.ref_gain_db=1e4"],
    ["channel.ref_gain_db=-1e4"],
    ["channel.bandwidth_hz=1e308", "channel.tx_power_dbm=300"],
    ["channel.model=al_hourani", "channel.tx_power_dbm=-1e4"],
    ["channel.shadowing_db=4", "channel.tx_power_dbm=1e4"],
    ["area.y_min=-1e308", "area.y_max=1e308"],
    ["flight.altitude_m=1e160"],
]
"""Finite inputs whose derived quantities overflow (issue 23 item 7), each a World.build."""


def derived_build(ov: list[str]) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        from marl_uav.config import load_scenario
        from marl_uav.schema import ConfigError
        from marl_uav.sim import World

        def go() -> None:
            World.build(load_scenario(None, [*SCEN, *ov]))

        return api_call(go, (ConfigError,))

    return run


def derived_env(view: str, ov: list[str]) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        import marl_uav
        from marl_uav.schema import ConfigError

        make = {"aec": marl_uav.raw_env, "parallel": marl_uav.parallel_env, "joint": marl_uav.joint_env}[view]

        def go() -> None:
            env = make(overrides=[*SCEN, *ov])
            env.reset(seed=0)
            if view == "joint":
                out = env.step(env.action_space.sample())
                if not np.isfinite(out[1]) or not np.isfinite(out[0]).all():
                    raise RuntimeError("non-finite reward or state")

        return api_call(go, (ConfigError,))

    return run


def _before_reset(view: str, call: str) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        import marl_uav

        make = {"aec": marl_uav.raw_env, "parallel": marl_uav.parallel_env, "joint": marl_uav.joint_env}[view]
        env = make(overrides=SCEN)
        if call == "step":
            act: Any = {"uav": np.zeros(1, np.float32)} if view == "parallel" else np.zeros(1, np.float32)
            if view == "joint":
                act = np.zeros(7, np.float32)
            return api_call(lambda: env.step(act))
        if call == "last":
            return api_call(lambda: env.last())
        if call == "observe":
            return api_call(lambda: env.observe("uav"))
        return api_call(lambda: env.state())

    return run


def _aec_all_gone(_: Path) -> str:
    import marl_uav

    env = marl_uav.raw_env(overrides=SCEN)
    env.reset(seed=0)
    while not all(env.terminations.values()):
        env.step(env.action_space(env.agent_selection).sample())
    while env.agents:
        env.step(None)
    return rejects(lambda: env.step(None), lambda: aec_snapshot(env))


def _par_step(value: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        env = _par_at_decision()
        return rejects(lambda: env.step(value), lambda: par_snapshot(env))

    return run


def _ctor(view: str, **kw: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        import marl_uav

        make = {"aec": marl_uav.raw_env, "parallel": marl_uav.parallel_env, "joint": marl_uav.joint_env}[view]
        return api_call(lambda: make(overrides=SCEN, **kw))

    return run


def _reset_options(view: str, options: Any, expect_rule: bool = False) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        import marl_uav

        make = {"aec": marl_uav.raw_env, "parallel": marl_uav.parallel_env, "joint": marl_uav.joint_env}[view]
        env = make(overrides=SCEN)
        env.reset(seed=0)
        if expect_rule:
            return accepted(lambda: env.reset(seed=1, options=options))
        return rejects(lambda: env.reset(seed=1, options=options), lambda: _snap(env.sim_state))

    return run


def _sim_foreign_state(_: Path) -> str:
    from marl_uav.config import load_scenario
    from marl_uav.sim import World, advance, reset

    w = _world()
    other = World.build(load_scenario(None, [*SCEN, "gds.count=4"]))
    st = reset(other, [0])
    return rejects(lambda: advance(w, st, np.zeros(1)), lambda: _snap(st))


def _sim_decide_twice(_: Path) -> str:
    from marl_uav.sim import advance, decide, reset

    w = _world()
    st = reset(w, [0])
    while not w.schedule.is_decision(st.slot):
        advance(w, st, np.zeros(1))
    decide(w, st, np.array([[True, False, False]]), np.array([[1, 0, 0]]))
    return rejects(lambda: decide(w, st, np.array([[False, True, True]]), np.array([[2, 2, 2]])), lambda: _snap(st))


def _sim_reset_seeds(seeds: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        from marl_uav.sim import reset

        w = _world()
        return api_call(lambda: reset(w, seeds))

    return run


def _guard_cause(tmp: Path) -> str:
    """Rewards so large their squares overflow float32: the guard stops the run and names the
    reward scale (not the learning rate) — `silent` about the cause otherwise."""
    out = cli(
        ["train", "--out", str(tmp / "r"), "--no-progress", *sets([*TINY, "scenario.reward.deviation_weight=1e30"])],
        tmp,
    )
    if out == "clear" and ("deviation_weight" not in LAST[0] or "lr_actor" in LAST[0]):
        return "silent"
    return out


def _nan_policy(run: Path) -> None:
    import torch

    p = run / "policy.pt"
    state = torch.load(p, weights_only=True)
    for net in state.values():
        for t in net.values():
            if t.is_floating_point():
                t.fill_(float("nan"))
    torch.save(state, p)


def _raw_pickle_policy(tmp: Path) -> str:
    rd = _copy_run(tmp)
    (rd / "policy.pt").write_bytes(pickle.dumps({"uav": 1}))
    return cli_sub(["evaluate", str(rd), "--episodes", "2"], tmp, keep=set(tree(tmp)))


def _limit(ov: list[str], tiny: bool = True) -> Callable[[Path], str]:
    def run(tmp: Path) -> str:
        base = TINY if tiny else ["train.tensorboard=false"]
        return cli_sub(["train", "--out", str(tmp / "r"), "--no-progress", *sets([*base, *ov])], tmp)

    return run


def _dry_run_base(tmp: Path, base: str) -> str:
    import yaml

    p = tmp / "exp.yaml"
    p.write_text(yaml.safe_dump({"name": "t", "methods": ["ft"], "seeds": [0], "base": base}))
    return cli(["sweep", "--config", str(p), "--dry-run"], tmp, keep={"exp.yaml"})


def _issue23_cases() -> list[Case]:
    c: list[Case] = []
    for ov in DERIVED:
        c.append(Case("derived", f"World.build {' '.join(ov)}", derived_build(ov)))
    for view in ("aec", "parallel", "joint"):
        for ov in (["channel.tx_power_dbm=1e4"], ["reward.deviation_weight=1e308"], ["channel.tx_power_dbm=-1e4"]):
            c.append(Case("derived", f"{view} env {' '.join(ov)}", derived_env(view, ov)))
    for ov in (["scenario.channel.tx_power_dbm=1e4"], ["scenario.channel.noise_dbm=-1e4"]):
        c.append(Case("derived", f"train --set {' '.join(ov)}", train_cli(ov)))
    for ov, tiny in (
        (["scenario.gds.count=100000"], False),
        (["scenario.flight.num_slots=100000000"], True),
        (["train.replay_episodes=1000000000000"], True),
        (["train.actor_hidden=1000000000"], True),
        (["train.threads=100000"], True),
        (["train.episodes=100000000000000000000"], True),
        # neighbours: the other sizes, and an estimate over this machine's memory
        (["train.critic_hidden=1000000000"], True),
        (["train.expert_hidden=1000000000"], True),
        (["scenario.gds.count=1000", "scenario.offload.max_offload=2", "train.replay_episodes=100000"], False),
    ):
        c.append(Case("limits", f"train {' '.join(ov)}", _limit(ov, tiny)))
    c += [
        Case("guard", "train lr_actor=1e300", train_cli(["train.lr_actor=1e300"])),
        Case("guard", "train lr_critic=1e300", train_cli(["train.lr_critic=1e300"])),
        Case("guard", "train deviation_weight=1e30: the guard names the reward scale", _guard_cause),
    ]
    for data, what in (
        (b"x: " + b"[" * 50000 + b"\n", "50,000 nested ["),
        (b"train: {[1, 2]: 3}\n", "a list as a key"),
        (b"train: {{a: 1}: 3}\n", "a mapping as a key"),
        (b"x:" + b"".join(b"\n" + b"  " * i + b"- " for i in range(1, 300)) + b"1\n", "300 nested block lists"),
    ):
        c.append(Case("config_file", f"run config: {what}", yaml_file(data)))
    c.append(
        Case("config_file", "--set 50,000 nested [", lambda p: cli(["scenario", "--set", "seed=" + "[" * 50000], p))
    )
    c += [
        Case("checkpoint", "evaluate: policy.pt with NaN weights", run_dir_cli("evaluate", _nan_policy)),
        Case("checkpoint", "evaluate: policy.pt a raw pickle (stderr in a child)", _raw_pickle_policy),
    ]
    for view, call in (
        ("aec", "step"),
        ("aec", "last"),
        ("aec", "observe"),
        ("aec", "state"),
        ("parallel", "step"),
        ("parallel", "state"),
        ("joint", "step"),
    ):
        c.append(Case("env_api", f"{view} {call}() before reset", _before_reset(view, call)))
    c += [
        Case("env_api", "aec step(None) after every agent is gone", _aec_all_gone),
        Case("env_api", "parallel step(None)", _par_step(None)),
        Case("env_api", "parallel step([...])", _par_step([np.zeros(1, np.float32)])),
        Case("env_api", "parallel step(array)", _par_step(np.zeros(7, np.float32))),
    ]
    for view in ("aec", "parallel", "joint"):
        c.append(Case("env_api", f"{view}(table=object())", _ctor(view, table=object())))
        c.append(Case("env_api", f"{view}(observe_entropy='false')", _ctor(view, observe_entropy="false")))
        rule = "rule: a dict's contents are not read (PettingZoo's api_test resets with options={'options': 1})"
        c.append(
            Case("env_api", f"{view} reset(options={{'x': 1}}) ({rule})", _reset_options(view, {"x": 1}, True), "rule")
        )
        c.append(Case("env_api", f"{view} reset(options=[1])", _reset_options(view, [1])))
    c += [
        Case("env_api", "aec(box_actions='no')", _ctor("aec", box_actions="no")),
        Case("env_api", "parallel(box_actions='no')", _ctor("parallel", box_actions="no")),
        Case("env_api", "aec(reward_at_turn='yes')", _ctor("aec", reward_at_turn="yes")),
        Case("env_api", "parallel(due_only=1)", _ctor("parallel", due_only=1)),
        Case("sim", "sim.reset(world, 5)", _sim_reset_seeds(5)),
        Case("sim", "sim.reset(world, '12')", _sim_reset_seeds("12")),
        Case("sim", "sim.advance a state from another World", _sim_foreign_state),
        Case("sim", "sim.decide twice in one slot", _sim_decide_twice),
        Case("config_value", "run --set train..episodes=5", config_set(["train..episodes=5"])),
        Case("config_value", "run --set .train.episodes=5", config_set([".train.episodes=5"])),
        Case("config_value", "flight.start outside the area", config_set(["scenario.flight.start=[0,-10]"])),
        Case(
            "config_value",
            "flight.end outside the area",
            config_set(["scenario.flight.start=[0,0]", "scenario.flight.end=[600,0]"]),
        ),
        Case("cli_args", "sweep --dry-run with base: /etc/hostname", lambda p: _dry_run_base(p, "/etc/hostname")),
        Case("cli_args", "sweep --dry-run with a missing base", lambda p: _dry_run_base(p, str(p / "none.yaml"))),
    ]
    return c


# -- issue 36: the third round ---------------------------------------------------------------------
EVIL = """
from pathlib import Path
Path(__file__).with_name("imported").write_text("ran")  # the import-time code no run may reach
import numpy as np

class Router:
    def scores(self, world, st, *, explore):
        return np.zeros((st.batch, world.num_gds))

class Heading:
    def heading(self, world, st, *, explore):
        return np.zeros(st.batch)

class Experts:
    def ratio_indices(self, world, st, selected, *, explore):
        return np.zeros(selected.shape, dtype=np.int64)
"""
PAYLOADS = [
    ("heading", "evilpart:Heading"),
    ("router", "evilpart:Router"),
    ("experts", "evilpart:Experts"),
    ("router", "evilpkg.parts:Router"),
    ("router", "this:Router"),
]
"""A part a config file names: modules beside the run (on sys.path, as with PYTHONPATH=.) whose
import writes `imported`, a package whose `__init__` does, and the standard library's `this`."""
_WATCHED = ("evilpart", "evilpkg", "evilpkg.parts", "this")


@contextlib.contextmanager
def _evil_on_path(tmp: Path) -> Iterator[None]:
    import importlib
    import sys

    (tmp / "evilpart.py").write_text(EVIL)
    (tmp / "evilpkg").mkdir(exist_ok=True)
    (tmp / "evilpkg" / "__init__.py").write_text(EVIL)
    (tmp / "evilpkg" / "parts.py").write_text(EVIL)
    had = {m for m in _WATCHED if m in sys.modules}
    sys.path.insert(0, str(tmp))
    importlib.invalidate_caches()
    try:
        yield
    finally:
        sys.path.remove(str(tmp))
        for m in _WATCHED:
            if m not in had:
                sys.modules.pop(m, None)


def _imported(tmp: Path, had: set[str]) -> bool:
    import sys

    return (tmp / "imported").exists() or any(m in sys.modules and m not in had for m in _WATCHED)


def _naming(path: Path, group: str, part: str) -> None:
    """A config file (a run's config.yaml or a run config) whose team names `part` for `group`."""
    import yaml

    data = yaml.safe_load(path.read_text()) if path.exists() else {}
    data.setdefault("train", {}).setdefault("team", {})[group] = part
    path.write_text(yaml.safe_dump(data))


def trust_case(how: str, group: str, part: str) -> Callable[[Path], str]:
    """A run directory / sweep file / config file naming `part`: clear iff refused in one line
    before anything imports it (an import is `dirty`)."""

    def run(tmp: Path) -> str:
        import sys

        import yaml

        had = {m for m in _WATCHED if m in sys.modules}
        with _evil_on_path(tmp):
            keep = set(tree(tmp))
            if how in ("evaluate", "single_agent"):
                rd = _copy_run(tmp)
                _naming(rd / "config.yaml", group, part)
                keep = set(tree(tmp))
                if how == "evaluate":
                    got = cli(["evaluate", str(rd), "--episodes", "2"], tmp, keep=keep)
                else:
                    import marl_uav
                    from marl_uav.schema import ConfigError

                    got = api_call(lambda: marl_uav.single_agent_env("router", others=rd), (ConfigError,))
            elif how in ("sweep_overrides", "sweep_grid"):
                exp: dict[str, Any] = {"name": "t", "methods": ["ft"], "seeds": [0], "overrides": list(TINY)}
                if how == "sweep_overrides":
                    exp["overrides"].append(f"train.team.{group}={part}")
                else:  # an ablation axis over the part (a method preset would override a base's team)
                    exp["grid"] = [{"key": f"train.team.{group}", "values": ["learned", part]}]
                (tmp / "exp.yaml").write_text(yaml.safe_dump(exp))
                keep = set(tree(tmp))
                got = cli(["sweep", "--config", str(tmp / "exp.yaml"), "--dry-run"], tmp, keep=keep)
            elif how == "train_config":
                _naming(tmp / "mine.yaml", group, part)
                keep = set(tree(tmp))
                got = cli(
                    ["train", "--config", "mine.yaml", "--out", "new", "--no-progress", *sets(TINY)], tmp, keep=keep
                )
            else:  # load_run_config(file) in code
                from marl_uav.schema import ConfigError
                from marl_uav.training.config import load_run_config

                _naming(tmp / "mine.yaml", group, part)
                got = api_call(lambda: load_run_config(tmp / "mine.yaml", list(TINY)), (ConfigError,))
            if _imported(tmp, had):
                return "dirty"  # the module ran, whatever came after
            if got == "clear" and "trust" not in LAST[0]:
                return "traceback"  # refused, but not by the trust rule (it must say how to opt in)
            return got

    return run


def trust_rule(how: str) -> Callable[[Path], str]:
    """What a run directory may still do: `plot` and `train --resume` read no part; the opt-ins
    (`--trust-parts`, a typed `--set`) import on purpose. `rule` when it works as documented."""

    def run(tmp: Path) -> str:
        import sys

        had = {m for m in _WATCHED if m in sys.modules}
        with _evil_on_path(tmp):
            rd = _copy_run(tmp)
            _naming(rd / "config.yaml", "router", "evilpart:Router")
            from marl_uav.cli import main

            argv = {
                "plot": ["plot", str(rd)],
                "resume": ["train", "--out", str(rd), "--resume", "--no-progress", *sets(TINY)],
                "trust_parts": ["evaluate", str(rd), "--episodes", "2", "--trust-parts", "evilpart"],
                "typed": [
                    "train",
                    "--out",
                    "typed",
                    "--no-progress",
                    *sets([*TINY, "train.team.router=evilpart:Router"]),
                ],
            }[how]
            with contextlib.redirect_stderr(io.StringIO()) as err, contextlib.redirect_stdout(io.StringIO()):
                try:
                    rc = main(argv)
                except SystemExit as exc:  # argparse: an option this version does not know
                    rc = exc.code if isinstance(exc.code, int) else 1
            LAST[0] = err.getvalue().strip()[:300]
            if rc != 0:
                return "traceback"
            return "rule" if _imported(tmp, had) == (how in ("trust_parts", "typed")) else "silent"

    return run


def _holding(out: Path) -> Any:
    import subprocess
    import sys

    hold = "import sys, time\nfrom marl_uav.locks import dir_lock\nwith dir_lock(sys.argv[1]):\n"
    hold += "    print('held', flush=True)\n    time.sleep(60)\n"
    p = subprocess.Popen([sys.executable, "-c", hold, str(out)], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "held"
    return p


def lock_alias(spelling: str, command: str) -> Callable[[Path], str]:
    """A run held through its real path; a second writer through another spelling of it."""

    def run(tmp: Path) -> str:
        import time

        rd = _copy_run(tmp)
        (tmp / "alias").symlink_to(rd, target_is_directory=True)
        (tmp / "sub").mkdir()
        out = {"symlink": tmp / "alias", "dotdot": tmp / "sub" / ".." / "run"}[spelling]
        holder = _holding(rd)
        try:
            keep = set(tree(tmp))
            t0 = time.perf_counter()
            if command == "train":
                got = cli(["train", "--out", str(out), "--resume", "--no-progress", *sets(TINY)], tmp, keep=keep)
            else:
                got = cli(["evaluate", str(out), "--episodes", "2"], tmp, keep=keep)
            slow = time.perf_counter() - t0 > 5.0
        finally:
            holder.kill()
            holder.wait()
        if got == "clear" and ("in use" not in LAST[0] or slow):
            return "traceback"
        return got

    return run


_NINE: dict[str, Path] = {}


def _nine_episodes() -> Path:
    """The uninterrupted 9-episode run the resumed ones must equal (trained once per process)."""
    if "run" not in _NINE:
        import atexit
        import shutil

        from marl_uav.training.config import load_run_config
        from marl_uav.training.trainer import train

        root = Path(tempfile.mkdtemp(prefix="hardening-nine-"))
        atexit.register(shutil.rmtree, root, ignore_errors=True)
        nine = [s.replace("train.episodes=6", "train.episodes=9") for s in TINY]
        _NINE["run"] = train(load_run_config(None, nine), root / "run", progress=False)
    return _NINE["run"]


def _log_rows(path: Path) -> list[dict[str, str]]:
    import csv

    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def log_cut(cut: str, legacy: bool = False) -> Callable[[Path], str]:
    """`log.csv` cut (truncate -s) then `train --resume` to 9 episodes: `rule` iff the resumed log
    equals the uninterrupted one (restored from the checkpoint's copy); with `legacy` (checkpoints
    without the copy) the clear refusal is expected."""

    def run(tmp: Path) -> str:
        rd = _copy_run(tmp)
        if legacy:
            import torch

            for name in ("checkpoint.pt", "checkpoint.prev.pt"):
                state = torch.load(rd / name, weights_only=True)
                state.pop("log", None)
                torch.save(state, rd / name)
        data = (rd / "log.csv").read_bytes()
        header = data.index(b"\n") + 1
        keep = {"-37": len(data) - 37, "-1": len(data) - 1, "-2": len(data) - 2, "0": 0, "10": 10}
        keep |= {"header": header, "header+5": header + 5, "half": len(data) // 2}
        (rd / "log.csv").write_bytes(data[: keep[cut]])
        nine = [s.replace("train.episodes=6", "train.episodes=9") for s in TINY]
        argv = ["train", "--out", str(rd), "--resume", "--no-progress", *sets(nine)]
        if legacy:
            return cli(argv, tmp, keep=set(tree(tmp)))
        from marl_uav.cli import main

        with contextlib.redirect_stderr(io.StringIO()) as err, contextlib.redirect_stdout(io.StringIO()):
            rc = main(argv)
        LAST[0] = err.getvalue().strip()[:300]
        if rc != 0:
            return "traceback"
        return "rule" if _log_rows(rd / "log.csv") == _log_rows(_nine_episodes() / "log.csv") else "silent"

    return run


def _torchrl_at_decision(b: int = 4) -> Any:
    import marl_uav

    env = marl_uav.torchrl_env(overrides=SCEN, num_envs=b, seed=0)
    td = env.reset()
    while True:
        td = env.rand_action(td)
        if bool(td["router", "mask"][0, 0]) and env._st.slot > 0:
            return env, td
        td = env.step(td)["next"]


def torchrl_bad(group: str, value: Any) -> Callable[[Path], str]:
    """At a decision slot: one group's action replaced (None: removed); every group is checked
    before the state changes."""

    def run(_: Path) -> str:
        import torch

        env, td = _torchrl_at_decision()
        td = td.clone()
        if value is None:
            del td[group, "action"]
        else:
            td[group] = td[group].empty()  # the group's sub-tensordict, its action replaced
            td.set((group, "action"), torch.as_tensor(value) if not isinstance(value, torch.Tensor) else value)

        def snap() -> Any:
            return _snap({"st": env._st, "seeds": env.episode_seeds})

        return rejects(lambda: env.step(td), snap)

    return run


def torchrl_seed(seed: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        import marl_uav

        env = marl_uav.torchrl_env(overrides=SCEN, num_envs=2, seed=0)
        return rejects(lambda: env.set_seed(seed), lambda: _snap(env._episode_rng.bit_generator.state))

    return run


def _single_at(agent: str) -> Any:
    import marl_uav

    env = marl_uav.single_agent_env(agent, overrides=SCEN)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    return env


def single_snapshot(env: Any) -> Any:
    return _snap({"st": env.ep.st, "sel": env._selected, "rng": env.np_random.bit_generator.state})


def single_bad(agent: str, action: Any) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        env = _single_at(agent)
        return rejects(lambda: env.step(action), lambda: single_snapshot(env))

    return run


def single_reset(seed: Any, good: bool = False) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        env = _single_at("router")
        if good:
            return accepted(lambda: env.reset(seed=seed))
        return rejects(lambda: env.reset(seed=seed), lambda: single_snapshot(env))

    return run


OVERFLOWS = [
    ["channel.shadowing_db=1000"],
    ["offload.payload_bits=1e-300"],
    ["area.x_min=0", "area.x_max=1e-300"],
]
"""Overrides every field check accepts whose observation bounds overflow float32 (issue 36 item 8)."""


def overflow_view(view: str, ov: list[str]) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        import marl_uav
        from marl_uav.schema import ConfigError

        make: dict[str, Callable[..., Any]] = {
            "aec": marl_uav.raw_env,
            "parallel": marl_uav.parallel_env,
            "joint": marl_uav.joint_env,
            "torchrl": lambda overrides: marl_uav.torchrl_env(overrides=overrides, num_envs=2),
            "single_agent": lambda overrides: marl_uav.single_agent_env("router", overrides=overrides),
        }

        def go() -> None:
            make[view](overrides=[*SCEN, *ov])

        out = api_call(go, (ConfigError,))
        field = ov[-1].split("=")[0]
        return "traceback" if out == "clear" and field not in LAST[0] else out

    return run


def _plot_file(content: bytes) -> Callable[[Path], str]:
    def run(tmp: Path) -> str:
        (tmp / "f").write_bytes(content)
        return cli(["plot", str(tmp / "f")], tmp, keep={"f"})

    return run


def _env_memory(what: str) -> Callable[[Path], str]:
    def run(_: Path) -> str:
        import marl_uav
        from marl_uav.schema import ConfigError

        if what == "num_envs":
            return api_call(lambda: marl_uav.torchrl_env(overrides=SCEN, num_envs=10**9), (ConfigError,))
        ov = [*SCEN, "data.synthetic_samples=2000000000"]
        if what == "torchrl":
            return api_call(lambda: marl_uav.torchrl_env(overrides=ov, num_envs=2), (ConfigError,))
        return api_call(lambda: marl_uav.raw_env(overrides=ov), (ConfigError,))

    return run


def _population_memory(tmp: Path) -> str:
    """A population whose members fit one by one but not together."""
    from marl_uav.training.config import load_run_config
    from marl_uav.training.limits import MEMORY_SHARE, estimated_bytes, physical_memory

    total = physical_memory()
    assert total is not None
    limit = MEMORY_SHARE * total
    one = estimated_bytes(load_run_config(None, [*TINY, "train.replay_episodes=2"]))
    per = estimated_bytes(load_run_config(None, [*TINY, "train.replay_episodes=3"])) - one
    replay = int((limit / 3 - one) / per)
    ov = [*TINY, f"train.replay_episodes={replay}"]
    return cli_sub(["train", "--out", str(tmp / "pop"), "--no-progress", "--seeds", "0,1,2,3", *sets(ov)], tmp)


def _disk_full(tmp: Path) -> str:
    """`ulimit -f 64` (64 KiB files): the first checkpoint cannot be written."""
    argv = ["train", "--out", str(tmp / "run"), "--no-progress", *sets(TINY)]
    got = cli_sub(argv, tmp, file_bytes=64 * 1024)
    return "traceback" if got == "clear" and "File too large" not in LAST[0] else got


def _issue36_cases() -> list[Case]:
    import torch

    c: list[Case] = []
    for how in ("evaluate", "single_agent", "sweep_overrides", "sweep_grid", "train_config", "load_run_config"):
        for group, part in PAYLOADS:
            c.append(Case("trust", f"{how}: train.team.{group}={part} from a file", trust_case(how, group, part)))
    for how, why in (
        ("plot", "plot reads the log, never the team"),
        ("resume", "train --resume takes the config from the command line and the checkpoint"),
        ("trust_parts", "--trust-parts evilpart: the user's opt-in"),
        ("typed", "a part typed in train --set is the user's"),
    ):
        c.append(Case("trust", f"rule: {why}", trust_rule(how), "rule"))
    for spelling in ("symlink", "dotdot"):
        for command in ("train", "evaluate"):
            c.append(
                Case("lock", f"{command} through a {spelling} spelling of a held run", lock_alias(spelling, command))
            )
    for cut in ("-37", "-1", "-2", "0", "10", "header", "header+5", "half"):
        rule = "rule: restored from the checkpoint's copy of the log"
        c.append(Case("resume_log", f"log.csv cut at {cut}, resumed ({rule})", log_cut(cut), "rule"))
    for cut in ("-37", "header+5"):
        c.append(Case("resume_log", f"log.csv cut at {cut}, checkpoints without its copy", log_cut(cut, True)))
    f32 = np.float32
    for group, value in (
        ("uav", np.zeros((4, 1, 2), f32)),
        ("uav", None),
        ("router", None),
        ("experts", None),
        ("uav", torch.zeros((4, 1, 1), dtype=torch.complex64)),
        ("uav", torch.full((4, 1, 1), float("nan"))),
        ("uav", torch.full((4, 1, 1), 4.0)),
        ("uav", torch.zeros((4, 1, 1), dtype=torch.bool)),
        ("router", torch.zeros((4, 1, 4))),
        ("router", torch.full((4, 1, 3), 1.5)),
        ("router", torch.zeros((4, 1, 3), dtype=torch.complex64)),
        ("experts", torch.zeros((4, 3))),
        ("experts", torch.zeros((4, 3, 2), dtype=torch.int64)),
        ("experts", torch.full((4, 3), 99, dtype=torch.int64)),
    ):
        shown = "missing" if value is None else f"{tuple(value.shape)} {value.dtype}"
        c.append(Case("env_action", f"torchrl {group} action {shown}", torchrl_bad(group, value)))
    for seed in (-1, 1.5, "x", True):
        c.append(Case("env_reset", f"torchrl set_seed({seed!r})", torchrl_seed(seed)))
    for agent, action in (
        ("router", np.array([0.1 + 1j, 0.2, 0.3])),
        ("router", np.array([True, False, True])),
        ("router", np.array([0.1, np.nan, 0.3], f32)),
        ("router", None),
        ("router", np.zeros(4, f32)),
        ("router", np.array(["0.5", "0.1", "0.2"])),
        ("router", np.array([0.1, 1.5, 0.3], f32)),
        ("experts", np.array([0.0, 1.0, 2.0])),
        ("experts", np.array([0, 9, 0])),
        ("experts", np.array([0, 1j, 0])),
        ("experts", None),
        ("experts", np.array([True, False, True])),
        ("experts", np.zeros(2, np.int64)),
        ("uav", np.array([0.1 + 0j])),
        ("uav", np.array([np.nan], f32)),
        ("uav", np.array([4.0], f32)),
        ("uav", None),
        ("uav", np.zeros(2, f32)),
        ("uav", np.array([True])),
    ):
        c.append(Case("env_action", f"single_agent {agent} {action!r}", single_bad(agent, action)))
    for seed in (-1, 1.5, "x", True, np.float64(2.0), [1]):
        c.append(Case("env_reset", f"single_agent reset(seed={seed!r})", single_reset(seed)))
    for seed in (np.int64(5), 2**64):
        c.append(Case("env_reset", f"single_agent reset(seed={seed!r})", single_reset(seed, True), "rule"))
    for ov in OVERFLOWS:
        for view in ("aec", "parallel", "joint", "torchrl", "single_agent"):
            c.append(Case("derived", f"{view} env {' '.join(ov)}", overflow_view(view, ov)))
        c.append(Case("derived", f"train --set {' '.join(ov)}", train_cli([f"scenario.{o}" for o in ov])))
    for content, what in ((b"x\n", "text"), (b"\xff\xfe\x00", "not UTF-8"), (b"[1, 2]", "a JSON list"), (b"{}", "{}")):
        c.append(Case("file", f"plot a file holding {what}", _plot_file(content)))
    c += [
        Case("limits", "train data.synthetic_samples=2e9", _limit(["scenario.data.synthetic_samples=2000000000"])),
        Case("limits", "aec env data.synthetic_samples=2e9", _env_memory("aec")),
        Case("limits", "torchrl env data.synthetic_samples=2e9", _env_memory("torchrl")),
        Case("limits", "torchrl_env(num_envs=10**9)", _env_memory("num_envs")),
        Case("limits", "train --seeds 0,1,2,3 whose members fit alone, not together", _population_memory),
        Case("debris", "train with ulimit -f 64 (the disk full at the first checkpoint)", _disk_full),
    ]
    return c


def all_cases() -> list[Case]:
    return [
        *_env_cases(),
        *_sim_cases(),
        *_config_cases(),
        *_file_cases(),
        *_debris_cases(),
        *_arg_cases(),
        *_issue23_cases(),
        *_issue36_cases(),
    ]


def classify(case: Case) -> str:
    import warnings

    with tempfile.TemporaryDirectory(prefix="hardening-") as d, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch warns about the crafted pickles; the cases judge the outcome
        cwd = os.getcwd()
        os.chdir(d)
        try:
            return case.run(Path(d))
        finally:
            os.chdir(cwd)


def main() -> None:
    import collections
    import sys
    import warnings

    warnings.simplefilter("ignore")
    counts: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    bad = []
    for case in all_cases():
        LAST[0] = ""
        got = classify(case)
        if "-v" in sys.argv:
            print(f"{case.cls:14s} {got:9s} {case.name}: {LAST[0]}")
        counts[case.cls][got] += 1
        counts["ALL"][got] += 1
        if got != case.expect:
            bad.append(f"  {case.cls:14s} {got:9s} {case.name}")
    cols = ("clear", "rule", "traceback", "silent", "dirty")
    print(f"{'class':14s} {'tried':>5s} " + " ".join(f"{c:>9s}" for c in cols))
    for cls, cnt in counts.items():
        print(f"{cls:14s} {sum(cnt.values()):5d} " + " ".join(f"{cnt[c]:9d}" for c in cols))
    print("not as expected:")
    print("\n".join(bad) or "  none")


if __name__ == "__main__":
    main()
