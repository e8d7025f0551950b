"""The multi-seed sweep runner: train → evaluate → bounds for every (method, grid point, seed).

Layout of a sweep directory (`--out`, default `runs/<experiment name>`):

    experiment.yaml           the experiment as run (resolved)
    runs/<run id>/train/      the trainer's run directory (`train(cfg, out_dir)`)
    runs/<run id>/result.json this run's metrics, bounds and config (written last: its presence
                              marks the run finished, so a re-run skips it)
    runs/<run id>/trajectories.npz   the policy's evaluation trajectories (B, N, 2)
    results.json              everything aggregated: per grid point a ComparisonTable (mean ± std
                              over seeds), per-run metrics, and the exact command
    results.md                the same tables in markdown

Each run: build its RunConfig (`load_run_config(base, method preset + overrides + grid point +
seed)`), `train(cfg, run_dir/train, resume=True)`, then `evaluate_run` (the run's team on the
test split `cfg.eval`, the reference points and the genie on its own paths, headroom). Runs go to a
local process pool (`workers`, spawn start method) or to Ray (`backend="ray"`,
`marl_uav.experiments.ray_backend`: `workers` tasks at a time, `cpus_per_run` each). The train and
load functions are injectable so tests (and users with their own trainers) need not run the
real trainer.
"""

from __future__ import annotations

import ctypes
import json
import multiprocessing as mp
import os
import re
import signal
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import ExitStack
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from agents.trust import allowed, call_allowing
from marl_uav.evaluation.bounds import with_headroom
from marl_uav.evaluation.table import ComparisonTable
from marl_uav.experiments.config import ExperimentConfig
from marl_uav.experiments.ray_backend import SweepFailed, run_ray
from marl_uav.files import atomic_write, remove_temp_files, write_json, write_text_atomic
from marl_uav.locks import dir_lock
from marl_uav.machine import machine
from marl_uav.outputs import check_creatable, removed_on_failure
from marl_uav.runs.evaluate import LoadFn, evaluate_run, load_policy
from marl_uav.runs.plots import draw_run_curve
from marl_uav.schema import ConfigError, dump_yaml, to_dict
from marl_uav.training.config import PRESETS, load_run_config
from marl_uav.training.population import MEMBER_FIELDS, flat_config, train_population
from marl_uav.training.rundir import CHECKPOINT, PREVIOUS, read_metrics
from marl_uav.training.trainer import train

RESULT = "result.json"
RESULTS_JSON = "results.json"
RESULTS_MD = "results.md"
TRAJECTORIES = "trajectories.npz"
BOUND_ROWS = ("local_only", "genie_reference_path", "greedy_reference_path", "bayes_foresight", "genie", "ceiling")
KEEP = (RESULT, CHECKPOINT, PREVIOUS)
"""Files that make a failed sweep's directory worth keeping: a finished run, a resumable training."""

TrainFn = Callable[..., Path]
"""`train(cfg, out_dir, *, resume, progress) -> run dir` (the trainer's signature)."""
ConfigFn = Callable[[str | None, list[str]], Any]
"""`load_run_config(path, overrides) -> RunConfig`."""


def default_train(cfg: Any, out_dir: Path, *, resume: bool = True, progress: bool = False) -> Path:
    return train(cfg, out_dir, resume=resume, progress=progress)


def default_load(run_dir: Path) -> tuple[Any, Any]:
    return load_policy(run_dir)


def default_config(path: str | None, overrides: list[str]) -> Any:
    return load_run_config(path, overrides)


def _label(value: Any) -> str:
    text = re.sub(r"[^A-Za-z0-9.+-]+", "_", str(value)).strip("_")
    return text or "x"


def grid_label(point: dict[str, Any]) -> str:
    """`d_max_m=400` style label of a grid point (the last part of each key); `default` if none."""
    if not point:
        return "default"
    return ",".join(f"{k.rsplit('.', 1)[-1]}={_label(v)}" for k, v in point.items())


def _yaml_value(value: Any) -> str:
    return json.dumps(value) if not isinstance(value, str) else value


@dataclass(frozen=True)
class RunSpec:
    """One (method, grid point, seed) run of a sweep."""

    method: str
    seed: int
    point: dict[str, Any]
    overrides: tuple[str, ...]
    base: str | None

    @property
    def run_id(self) -> str:
        return f"{self.method}__{_label(grid_label(self.point))}__seed{self.seed}"

    @property
    def group(self) -> str:
        return grid_label(self.point)


def plan_runs(exp: ExperimentConfig, extra_overrides: Sequence[str] = ()) -> list[RunSpec]:
    """Every run of `exp`, grid point major, then method, then seed. `extra_overrides` (the
    command line's `--set`) apply last."""
    runs = []
    for point in exp.grid_points():
        grid = [f"{k}={_yaml_value(v)}" for k, v in point.items()]
        for method in exp.methods:
            for seed in exp.seeds:
                ov = (*PRESETS[method], *exp.overrides, *grid, f"train.seed={seed}", *extra_overrides)
                runs.append(RunSpec(method=method, seed=seed, point=point, overrides=ov, base=exp.base))
    return runs


def run_one(
    spec: RunSpec,
    sweep_dir: str,
    train_fn: TrainFn | None = None,
    load_fn: LoadFn | None = None,
    config_fn: ConfigFn | None = None,
) -> dict[str, Any]:
    """Train, evaluate and bound one run; returns (and writes) its result record. Finished runs
    (a `result.json`) are read back, not redone."""
    run_dir = Path(sweep_dir) / "runs" / spec.run_id
    done = run_dir / RESULT
    if done.is_file():
        record = json.loads(done.read_text())
        if record.get("overrides") != list(spec.overrides) or not _same_base(record, spec, config_fn):
            raise ConfigError(
                f"{done}: this run was finished with other settings (overrides {record.get('overrides')}, base "
                f"{record.get('base')}); now asked for {list(spec.overrides)}, base {spec.base}. Use another --out "
                "or delete the run directory to redo it"
            )
        return dict(record, skipped=True)
    train_fn = train_fn or default_train
    load_fn = load_fn or default_load
    config_fn = config_fn or default_config
    t0 = time.perf_counter()
    cfg = config_fn(spec.base, list(spec.overrides))
    with removed_on_failure(run_dir, keep=KEEP):
        return _run_one(spec, run_dir, cfg, t0, train_fn, load_fn)


def _same_base(record: dict[str, Any], spec: RunSpec, config_fn: ConfigFn | None) -> bool:
    """The finished run started from the same base: the same path, or (a moved checkout, a
    snapshot) a base that resolves to the same run config."""
    if record.get("base") == spec.base:
        return True
    if record.get("base") is None or spec.base is None or "config" not in record:
        return False
    cfg = (config_fn or default_config)(spec.base, list(spec.overrides))
    return bool(to_dict(cfg) == record["config"])


def _run_one(
    spec: RunSpec,
    run_dir: Path,
    cfg: Any,
    t0: float,
    train_fn: TrainFn,
    load_fn: LoadFn,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    done = run_dir / RESULT
    run_dir.mkdir(parents=True, exist_ok=True)
    trained = Path(train_fn(cfg, run_dir / "train", resume=True, progress=False))
    if read_metrics(trained).trained:
        draw_run_curve(trained, cfg.method)
    t_train = time.perf_counter() - t0
    ev = evaluate_run(trained, load=load_fn)
    world, bounds = ev.world, ev.bounds
    record = {
        "run_id": spec.run_id,
        "method": spec.method,
        "seed": spec.seed,
        "group": spec.group,
        "grid": spec.point,
        "overrides": list(spec.overrides),
        "base": spec.base,
        "train_dir": str(trained),
        "metrics": ev.metrics,
        "bounds": {name: with_headroom(b.metrics, bounds) for name, b in bounds.items()},
        "config": to_dict(ev.cfg),
        "train_s": t_train,
        "eval_s": time.perf_counter() - t0 - t_train,
        "machine": machine(),
        **(extra or {}),
    }
    atomic_write(
        run_dir / TRAJECTORIES,
        lambda tmp: np.savez_compressed(
            tmp, policy=ev.result.trajectories_BN2, reference=world.ref_xy_N2, gd_xy=world.gd_xy_K2
        ),
    )
    write_json(done, record)
    return record


def _run_local(
    specs: list[RunSpec],
    sweep_dir: Path,
    workers: int,
    fns: tuple[Any, Any, Any],
    progress: bool,
    groups: list[list[RunSpec]] | None = None,
    population_threads: int = 1,
) -> list[dict[str, Any]]:
    """Every run in this process (`workers` = 1) or a spawn pool; with `groups` (population
    mode, `population_groups`) each job is one population (`run_population`), else one run."""
    jobs: list[list[RunSpec]] = groups if groups is not None else [[s] for s in specs]
    job: Callable[..., list[dict[str, Any]]] = (
        partial(run_population, threads=population_threads) if groups is not None else _run_single
    )
    bar = tqdm(total=len(specs), desc="sweep", unit="run", disable=not progress, dynamic_ncols=True)
    out: list[dict[str, Any]] = []
    try:
        if workers <= 1:
            for g in jobs:
                out.extend(job(g, str(sweep_dir), *fns))
                bar.update(len(g))
            return out
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=die_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            trusted = allowed()  # a spawned worker starts with no trust of its own: hand it the sweep's
            futs = {pool.submit(call_allowing, trusted, job, g, str(sweep_dir), *fns): g for g in jobs}
            for f in as_completed(futs):
                out.extend(f.result())
                bar.update(len(futs[f]))
        return out
    finally:
        bar.close()


PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal the kernel sends this process when its parent dies (Linux)."""


def die_with_parent(parent_pid: int) -> None:
    """Pool worker initializer: the worker dies with the sweep that started it (a killed `sweep`
    must not leave workers writing into its directory). On Linux the kernel sends SIGKILL when
    the parent dies (`prctl(PR_SET_PDEATHSIG)`); a daemon thread also polls the parent pid every
    0.2 s (other systems, and a parent that died before the prctl)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the watchdog below does it
        pass

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.2)
        os._exit(1)

    if os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _run_single(specs: list[RunSpec], sweep_dir: str, *fns: Any) -> list[dict[str, Any]]:
    return [run_one(s, sweep_dir, *fns) for s in specs]


def population_groups(
    specs: Sequence[RunSpec], config_fn: ConfigFn | None = None, max_members: int | None = None
) -> list[list[RunSpec]]:
    """The runs grouped into populations (`marl_uav.training.population`): runs whose resolved
    configs are equal outside `MEMBER_FIELDS` (seed, exploration schedule, d_max) train together;
    groups in plan order, members in plan order; a group larger than `max_members` is cut into
    near-equal populations of at most that many (so `--workers` can share the work out)."""
    config_fn = config_fn or default_config
    groups: dict[str, list[RunSpec]] = {}
    for s in specs:
        flat = flat_config(config_fn(s.base, list(s.overrides)))
        key = json.dumps({k: v for k, v in flat.items() if k not in MEMBER_FIELDS}, sort_keys=True, default=str)
        groups.setdefault(key, []).append(s)
    if max_members is None:
        return list(groups.values())
    if max_members < 1:
        raise ConfigError(f"--population-size: must be >= 1, got {max_members}")
    out = []
    for g in groups.values():
        parts = -(-len(g) // max_members)
        edges = [round(i * len(g) / parts) for i in range(parts + 1)]
        out += [g[a:b] for a, b in zip(edges[:-1], edges[1:])]
    return out


def run_population(
    specs: list[RunSpec],
    sweep_dir: str,
    train_fn: TrainFn | None = None,
    load_fn: LoadFn | None = None,
    config_fn: ConfigFn | None = None,
    *,
    threads: int = 1,
) -> list[dict[str, Any]]:
    """One population job: the finished members are read back (as `run_one` does), the others
    train as one population (`train_population`, resuming their checkpoints) and each gets its
    `result.json` exactly as `run_one` writes it (its `train_s` is the population's wall time).
    `threads`: `train_population`'s. A custom `train_fn` trains the members one by one (it has
    no population form)."""
    config_fn = config_fn or default_config
    load_fn = load_fn or default_load
    records: dict[str, dict[str, Any]] = {}
    todo = []
    for s in specs:
        if (Path(sweep_dir) / "runs" / s.run_id / RESULT).is_file():
            records[s.run_id] = run_one(s, sweep_dir, train_fn, load_fn, config_fn)  # the finished-run check
        else:
            todo.append(s)
    if todo:
        t0 = time.perf_counter()
        cfgs = [config_fn(s.base, list(s.overrides)) for s in todo]
        dirs = [Path(sweep_dir) / "runs" / s.run_id for s in todo]
        with ExitStack() as stack:
            for d in dirs:
                stack.enter_context(removed_on_failure(d, keep=KEEP))
                d.mkdir(parents=True, exist_ok=True)
            if train_fn is None:
                train_population(cfgs, [d / "train" for d in dirs], resume=True, progress=False, threads=threads)
            else:
                for c, d in zip(cfgs, dirs):
                    train_fn(c, d / "train", resume=True, progress=False)
            wall = time.perf_counter() - t0
            for c, d in zip(cfgs, dirs):
                if read_metrics(d / "train").trained:
                    draw_run_curve(d / "train", c.method)
            for s, c, d in zip(todo, cfgs, dirs):
                trained = d / "train"
                start = time.perf_counter() - wall  # so that _run_one's train_s is the population's wall

                def done_already(cfg: Any, out: Path, *, resume: bool = True, progress: bool = False) -> Path:
                    return out

                # train_s is the population's wall, shared: population_members says by how many
                records[s.run_id] = _run_one(s, d, c, start, done_already, load_fn, {"population_members": len(todo)})
                assert Path(records[s.run_id]["train_dir"]) == trained
    return [records[s.run_id] for s in specs]


def run_sweep(
    exp: ExperimentConfig,
    out_dir: str | Path,
    *,
    workers: int = 1,
    backend: str = "local",
    cpus_per_run: float = 1.0,
    extra_overrides: Sequence[str] = (),
    command: str | None = None,
    train_fn: TrainFn | None = None,
    load_fn: LoadFn | None = None,
    config_fn: ConfigFn | None = None,
    progress: bool = True,
    population: bool = False,
    population_threads: int = 1,
    population_size: int | None = None,
) -> Path:
    """Run every unfinished run of `exp` and (re)write the aggregated results; returns the path
    of `results.json`. Already finished runs are skipped (resumable). `population`: the runs that
    differ only in seed (and the other population member fields) train as one population each
    (`population_groups`, `run_population`; `workers` populations at a time, each updating its
    members on `population_threads` threads, at most `population_size` members each)."""
    if workers < 1:
        raise ConfigError(f"--workers: must be >= 1, got {workers}")
    if backend not in ("local", "ray"):
        raise ConfigError(f"--backend: expected local or ray, got {backend!r}")
    if population_size is not None and population_size < 1:
        raise ConfigError(f"--population-size: must be >= 1, got {population_size}")
    if population_threads < 1:
        raise ConfigError(f"--population-threads: must be >= 1, got {population_threads}")
    if population and backend != "local":
        raise ConfigError(f"--population: trains on the local backend only, got --backend {backend}")
    sweep_dir = Path(out_dir)
    check_creatable(sweep_dir)
    specs = plan_runs(exp, extra_overrides)
    # Resolve every config up front: a bad override fails before hours of training, naming the field.
    config_fn_ = config_fn or default_config
    for s in specs:
        config_fn_(s.base, list(s.overrides))
    with (
        dir_lock(sweep_dir),
        removed_on_failure(sweep_dir, keep=KEEP),
    ):  # a failed sweep leaves only finished or resumable runs
        sweep_dir.mkdir(parents=True, exist_ok=True)
        remove_temp_files(sweep_dir)  # a killed sweep's results.json / results.md writes (under the lock)
        dump_yaml(exp, sweep_dir / "experiment.yaml")
        fns = (train_fn, load_fn, config_fn)
        if backend == "ray":  # marl_uav.experiments.ray_backend: workers cap, per-run CPUs, failures kept apart
            records, failed = run_ray(
                specs, sweep_dir, run_one, fns, workers=workers, cpus_per_run=cpus_per_run, progress=progress
            )
            path = write_results(exp, sweep_dir, records, command=command, extra_overrides=extra_overrides)
            if failed:
                raise SweepFailed(failed, path)
            return path
        groups = population_groups(specs, config_fn, population_size) if population else None
        records = _run_local(specs, sweep_dir, workers, fns, progress, groups, population_threads)
        return write_results(exp, sweep_dir, records, command=command, extra_overrides=extra_overrides)


def collect_records(sweep_dir: str | Path) -> list[dict[str, Any]]:
    """The finished runs' records under a sweep directory."""
    return [json.loads(p.read_text()) for p in sorted(Path(sweep_dir).glob(f"runs/*/{RESULT}"))]


def group_tables(exp: ExperimentConfig, records: list[dict[str, Any]]) -> dict[str, ComparisonTable]:
    """Per grid point, a ComparisonTable: each method over its seeds, its own genie-on-path
    bound, and the scenario bounds (identical across runs of a grid point; one per seed kept)."""
    tables: dict[str, ComparisonTable] = {}
    for point in exp.grid_points():
        label = grid_label(point)
        recs = [r for r in records if r["group"] == label]
        table = ComparisonTable(title=f"{exp.name} — {label}")
        for method in exp.methods:
            mine = sorted((r for r in recs if r["method"] == method), key=lambda r: r["seed"])
            if not mine:
                continue
            table.add(method, [r["metrics"] for r in mine])
            paths = [r["bounds"]["genie_policy_path"] for r in mine if "genie_policy_path" in r["bounds"]]
            if paths:
                table.add(f"genie_policy_path:{method}", paths, kind="bound")
        if recs:
            first_method = recs[0]["method"]
            ref = sorted((r for r in recs if r["method"] == first_method), key=lambda r: r["seed"])
            for name in BOUND_ROWS:
                if all(name in r["bounds"] for r in ref):  # (runs finished before a row existed lack it)
                    table.add(name, [r["bounds"][name] for r in ref], kind="bound")
        tables[label] = table
    return tables


def write_results(
    exp: ExperimentConfig,
    sweep_dir: str | Path,
    records: list[dict[str, Any]] | None = None,
    *,
    command: str | None = None,
    extra_overrides: Sequence[str] = (),
) -> Path:
    """Aggregate the finished runs into results.json and results.md (write-then-rename)."""
    sweep_dir = Path(sweep_dir)
    records = collect_records(sweep_dir) if records is None else records
    records = sorted((dict(r) for r in records), key=lambda r: r["run_id"])
    for r in records:
        r.pop("skipped", None)
    tables = group_tables(exp, records)
    expected = len(plan_runs(exp, extra_overrides))
    data = {
        "experiment": exp.name,
        "description": exp.description,
        "command": command,
        "extra_overrides": list(extra_overrides),
        "experiment_config": to_dict(exp),
        "grid_keys": [a.key for a in exp.grid],
        "runs_finished": len(records),
        "runs_planned": expected,
        "groups": [
            {"label": label, "grid": point, "table": tables[label].to_dict()}
            for point in exp.grid_points()
            for label in [grid_label(point)]
        ],
        "runs": [
            {k: r[k] for k in ("run_id", "method", "seed", "group", "grid", "metrics", "bounds")} for r in records
        ],
    }
    path = write_json(sweep_dir / RESULTS_JSON, data)
    md = [f"# {exp.name}", "", exp.description, ""]
    if command:
        md += ["Reproduce with:", "", f"    {command}", ""]
    md += [f"{len(records)} of {expected} runs finished; mean ± std over seeds {list(exp.seeds)}.", ""]
    for point in exp.grid_points():
        md += [tables[grid_label(point)].to_markdown(), ""]
    write_text_atomic(sweep_dir / RESULTS_MD, "\n".join(md))
    return path
