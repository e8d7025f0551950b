"""The sweep runner with an injected fast train function, the experiment schema, and the CLIs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from agents.base import ComposedTeam
from agents.heuristics import (
    GreedyEntropyRouter,
    MaxFeasibleRatio,
    RandomExperts,
    RandomHeading,
    ReferenceFollower,
)
from marl_uav.cli import main
from marl_uav.experiments.config import ExperimentConfig, GridAxis, load_experiment
from marl_uav.experiments.runner import RESULT, plan_runs, run_sweep
from marl_uav.schema import ConfigError, dump_yaml

FAST = (
    "scenario.data.table=synthetic",
    "scenario.data.synthetic_samples=300",
    "scenario.gds.count=3",
    "scenario.offload.max_offload=2",
    "eval.episodes=6",
)


def fake_train(cfg: Any, out_dir: Path, *, resume: bool = True, progress: bool = False) -> Path:
    """Stands in for the trainer: saves the resolved config and counts its calls."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dump_yaml(cfg, out / "config.yaml")
    with (out / "calls.txt").open("a") as fh:
        fh.write("x")
    return out


def fake_load(run_dir: Path) -> tuple[Any, Any]:
    from marl_uav.training.config import load_run_config

    cfg = load_run_config(Path(run_dir) / "config.yaml")
    if cfg.method == "ft":
        team = ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), MaxFeasibleRatio())
    else:  # "gi" etc.: a seeded random flight with GI's inference
        team = ComposedTeam(RandomHeading(seed=cfg.train.loop.seed), GreedyEntropyRouter(), RandomExperts())
    return cfg, team


def _exp(**kw: Any) -> ExperimentConfig:
    base: dict[str, Any] = {
        "name": "tiny",
        "methods": ("ft", "gi"),
        "seeds": (0, 1),
        "overrides": FAST,
        "grid": (GridAxis(key="scenario.reward.d_max_m", values=(20.0, 800.0)),),
    }
    base.update(kw)
    return ExperimentConfig(**base)


def test_sweep_runs_aggregates_and_resumes(tmp_path: Path) -> None:
    exp = _exp()
    out = tmp_path / "sweep"
    path = run_sweep(
        exp, out, train_fn=fake_train, load_fn=fake_load, command="marl-uav sweep --config x", progress=False
    )
    data = json.loads(path.read_text())
    assert data["runs_finished"] == data["runs_planned"] == 8
    assert [g["label"] for g in data["groups"]] == ["d_max_m=20.0", "d_max_m=800.0"]
    tight, loose = (g["table"] for g in data["groups"])
    names = [r["name"] for r in tight["rows"]]
    assert names == [
        "ft",
        "genie_policy_path:ft",
        "gi",
        "genie_policy_path:gi",
        "local_only",
        "genie_reference_path",
        "greedy_reference_path",
        "bayes_foresight",
        "genie",
        "ceiling",
    ]
    ft = tight["rows"][0]
    assert ft["runs"] == 2 and ft["cells"]["accuracy"]["std"] == 0.0  # deterministic heuristic: seeds agree
    gi = tight["rows"][2]
    assert gi["cells"]["accuracy"]["n"] == 2
    # d_max only changes the constraint share here: the follower (d_dev ~14 m) meets 20 m, random flights do not.
    assert ft["cells"]["within_d_max"]["mean"] == 1.0
    assert loose["rows"][2]["cells"]["within_d_max"]["mean"] == 1.0
    assert tight["rows"][2]["cells"]["within_d_max"]["mean"] == 0.0
    md = (out / "results.md").read_text()
    assert "marl-uav sweep --config x" in md and md.count("| ft | 2 |") == 2
    runs = sorted(p.parent.name for p in out.glob(f"runs/*/{RESULT}"))
    assert runs == sorted(s.run_id for s in plan_runs(exp)) and len(runs) == 8
    rec = json.loads((out / "runs" / runs[0] / RESULT).read_text())
    assert rec["config"]["scenario"]["gds"]["count"] == 3 and "genie_policy_path" in rec["bounds"]
    assert set(rec["machine"]) == {"cpu_model", "cpu_capability", "torch", "numpy"}
    assert (out / "runs" / runs[0] / "trajectories.npz").is_file()
    # Resumable: a finished run is not trained again; a missing one is.
    victim = out / "runs" / runs[0]
    (victim / RESULT).unlink()
    again = run_sweep(
        exp, out, train_fn=fake_train, load_fn=fake_load, command="marl-uav sweep --config x", progress=False
    )
    assert (victim / "train" / "calls.txt").read_text() == "xx"
    assert (out / "runs" / runs[1] / "train" / "calls.txt").read_text() == "x"
    assert json.loads(again.read_text())["groups"] == data["groups"]
    # Finished runs are reused only for the same settings: other --set values are an error, not a silent mix.
    with pytest.raises(ConfigError, match="other settings"):
        run_sweep(exp, out, extra_overrides=["eval.episodes=7"], train_fn=fake_train, load_fn=fake_load, progress=False)


@pytest.mark.slow
def test_sweep_on_a_process_pool_matches_in_process(tmp_path: Path) -> None:
    exp = _exp(methods=("gi",), seeds=(3,), grid=())
    a = run_sweep(exp, tmp_path / "a", train_fn=fake_train, load_fn=fake_load, progress=False)
    exp2 = _exp(methods=("gi",), seeds=(3, 4), grid=())
    b = run_sweep(exp2, tmp_path / "b", workers=2, train_fn=fake_train, load_fn=fake_load, progress=False)
    ra = json.loads(a.read_text())["runs"][0]
    rb = [r for r in json.loads(b.read_text())["runs"] if r["seed"] == 3][0]
    assert ra["metrics"] == rb["metrics"]


def test_ray_backend_without_ray_is_a_clear_error(tmp_path: Path) -> None:
    try:
        import ray  # noqa: F401

        pytest.skip("ray is installed")
    except ImportError:
        pass
    with pytest.raises(ConfigError, match="ray"):
        run_sweep(_exp(), tmp_path, backend="ray", train_fn=fake_train, load_fn=fake_load, progress=False)


def test_bad_experiments_are_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="methods"):
        _exp(methods=("hdrl_moe", "nope"))
    with pytest.raises(ConfigError, match="train.seed"):
        _exp(overrides=("train.seed=3",))
    with pytest.raises(ConfigError, match="seeds"):
        _exp(seeds=(1, 1))
    with pytest.raises(ConfigError, match="grid.values"):
        GridAxis(key="scenario.reward.d_max_m", values=())
    f = tmp_path / "e.yaml"
    f.write_text(yaml.safe_dump({"name": "x", "methods": ["ft"], "seedz": [0]}))
    with pytest.raises(ConfigError, match="seedz"):
        load_experiment(f)
    with pytest.raises(ConfigError, match="workers"):
        run_sweep(_exp(), tmp_path / "w", workers=0, train_fn=fake_train, load_fn=fake_load)
    # A bad run-config override fails before any training, naming the field.
    with pytest.raises(ConfigError, match="scenario.gds.countt"):
        run_sweep(
            _exp(overrides=(*FAST, "scenario.gds.countt=3")),
            tmp_path / "b",
            train_fn=fake_train,
            load_fn=fake_load,
            progress=False,
        )
    assert not list((tmp_path / "b").glob("runs/*"))


@pytest.mark.parametrize("name", ["default_table", "paper_fig3"])
def test_shipped_experiment_files_load(name: str) -> None:
    exp, _ = load_experiment(Path(__file__).parents[1] / "configs" / "experiments" / f"{name}.yaml")
    assert set(exp.methods) >= {"hdrl_moe", "hdrl", "hdrl_ue", "ft", "gi"} and exp.seeds == (0, 1, 2)
    runs = plan_runs(exp)
    assert len(runs) == len(exp.methods) * 3 * len(exp.grid_points())
    if name == "paper_fig3":
        # the paper's 0.8 km first (Table IV), its 0.4–1.0 km range, then where d_max binds here
        assert [p["scenario.reward.d_max_m"] for p in exp.grid_points()] == [800, 600, 1000, 400, 200, 100]
    else:
        assert "scenario.reward.d_max_m=800" in exp.overrides and "scenario.offload.max_offload=2" in exp.overrides


def test_methods_are_presets_and_a_grid_ablates_parts() -> None:
    from marl_uav.training.config import load_run_config

    exp = _exp(
        methods=("hdrl_moe", "hdrl_ue", "gi"),
        seeds=(0,),
        grid=(GridAxis(key="train.team.experts", values=("learned", "fixed_max")),),
    )
    runs = plan_runs(exp)
    cfgs = {(r.method, r.point["train.team.experts"]): load_run_config(r.base, list(r.overrides)) for r in runs}
    assert len(cfgs) == 6
    # The grid applies after the preset: it swaps the experts of every method.
    assert cfgs[("hdrl_moe", "learned")].method == "hdrl_moe"
    assert cfgs[("hdrl_ue", "learned")].method == "hdrl_ue"
    assert cfgs[("gi", "learned")].train.team.router == "greedy_entropy"
    assert cfgs[("gi", "learned")].train.team.experts == "learned"
    assert cfgs[("hdrl_moe", "fixed_max")].method == "team:experts=fixed_max"
    ue = cfgs[("hdrl_ue", "fixed_max")]
    assert ue.train.team.experts == "fixed_max" and not ue.scenario.observation.observe_entropy


def test_cli_dry_run_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "exp.yaml"
    f.write_text(
        yaml.safe_dump(
            {
                "name": "tiny",
                "methods": ["ft"],
                "seeds": [0, 1],
                "overrides": list(FAST),
                "grid": [{"key": "scenario.reward.d_max_m", "values": [400, 800]}],
            }
        )
    )
    assert main(["sweep", "--config", str(f), "--dry-run", "--set", "train.episodes=3"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 and lines[0].startswith("ft__d_max_m_400__seed0") and "train.episodes=3" in lines[0]
    exp, _ = load_experiment(f)
    res = run_sweep(exp, tmp_path / "s", train_fn=fake_train, load_fn=fake_load, progress=False)
    assert main(["plot", "--results", str(res), "--out", str(tmp_path / "fig")]) == 0
    pngs = sorted(p.name for p in (tmp_path / "fig").glob("*.png"))
    assert pngs == ["accuracy_vs_d_max_m.png", "success_per_gd_d_max_m800.png"]
    assert main(["sweep", "--config", str(tmp_path / "missing.yaml")]) == 2


def test_analysis_notebook_runs_on_a_sweep(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib

    matplotlib.use("Agg")
    nb = json.loads((Path(__file__).parents[1] / "analysis" / "results.ipynb").read_text())
    assert nb["nbformat"] == 4 and all(c["cell_type"] in ("markdown", "code") for c in nb["cells"])
    assert all(c.get("outputs", []) == [] for c in nb["cells"] if c["cell_type"] == "code")
    exp = _exp(methods=("ft",), seeds=(0, 1))
    res = run_sweep(exp, tmp_path / "s", train_fn=fake_train, load_fn=fake_load, progress=False)
    monkeypatch.setenv("MARL_UAV_RESULTS", str(res))
    scope: dict[str, Any] = {}
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            exec("".join(cell["source"]), scope)  # noqa: S102 - our own notebook
    assert scope["label"] == "d_max_m=800.0" and scope["names"] == ["ft"]
    import matplotlib.pyplot as plt

    plt.close("all")


def test_variants_tie_keys_and_cross_the_grid(tmp_path: Path) -> None:
    exp = _exp(methods=("ft",), seeds=(0,), variants=({}, {"scenario.gds.count": 4, "scenario.offload.max_offload": 1}))
    points = exp.grid_points()
    assert len(points) == 4 and points[1] == {
        "scenario.reward.d_max_m": 20.0,
        "scenario.gds.count": 4,
        "scenario.offload.max_offload": 1,
    }
    res = json.loads(run_sweep(exp, tmp_path / "v", train_fn=fake_train, load_fn=fake_load, progress=False).read_text())
    assert [g["label"] for g in res["groups"]] == [
        "d_max_m=20.0",
        "d_max_m=20.0,count=4,max_offload=1",
        "d_max_m=800.0",
        "d_max_m=800.0,count=4,max_offload=1",
    ]
    recs = [json.loads(p.read_text()) for p in (tmp_path / "v").glob(f"runs/*/{RESULT}")]
    assert sorted(
        (r["config"]["scenario"]["gds"]["count"], r["config"]["scenario"]["offload"]["max_offload"]) for r in recs
    ) == [(3, 2), (3, 2), (4, 1), (4, 1)]
    with pytest.raises(ConfigError, match="variants\\[0\\].*grid axis"):
        _exp(variants=({"scenario.reward.d_max_m": 5.0},))
    with pytest.raises(ConfigError, match="variants\\[1\\].*repeats"):
        _exp(variants=({"train.decay": 0.9}, {"train.decay": 0.9}))
    with pytest.raises(ConfigError, match="variants\\[0\\].*dotted"):
        _exp(variants=({"decay": 0.9},))
    with pytest.raises(ConfigError, match="train.seed"):
        _exp(variants=({"train.seed": 4},))


def test_a_finished_run_is_reused_from_a_moved_base(tmp_path: Path) -> None:
    """A sweep resumed from another checkout (the base file at another path, same content)
    reuses its finished runs; a base with other content is still refused."""
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("train:\n  lr_actor: 0.001\n")
    b.write_text(a.read_text())
    exp = _exp(methods=("ft",), seeds=(0,), grid=(), base=str(a))
    run_sweep(exp, tmp_path / "s", train_fn=fake_train, load_fn=fake_load, progress=False)
    run_sweep(
        _exp(methods=("ft",), seeds=(0,), grid=(), base=str(b)),
        tmp_path / "s",
        train_fn=fake_train,
        load_fn=fake_load,
        progress=False,
    )
    assert (next((tmp_path / "s").glob("runs/*/train")) / "calls.txt").read_text() == "x"
    b.write_text("train:\n  lr_actor: 0.002\n")
    with pytest.raises(ConfigError, match="other settings"):
        run_sweep(
            _exp(methods=("ft",), seeds=(0,), grid=(), base=str(b)),
            tmp_path / "s",
            train_fn=fake_train,
            load_fn=fake_load,
            progress=False,
        )


SECTION_V = {  # experiment file: (runs planned, methods)
    "paper_fig3": (108, 6),
    "tradeoff_fig3": (108, 6),
    "tradeoff_main": (18, 6),
    "paper_noniid": (18, 6),
    "tradeoff_noniid": (18, 6),
    "paper_table5": (24, 2),
    "tradeoff_table5": (24, 2),
    "paper_table5_large": (6, 1),
    "tradeoff_table5_large": (6, 1),
    "paper_table3": (57, 1),
}


@pytest.mark.parametrize("name", sorted(SECTION_V))
def test_section_v_experiment_files_resolve(name: str) -> None:
    from marl_uav.training.config import load_run_config

    exp, _ = load_experiment(Path(__file__).parents[1] / "configs" / "experiments" / f"{name}.yaml")
    runs = plan_runs(exp)
    assert (len(runs), len(exp.methods)) == SECTION_V[name] and exp.seeds == (0, 1, 2)
    cfgs = [load_run_config(r.base, list(r.overrides)) for r in runs]
    scen = {c.scenario.data.table for c in cfgs}
    assert scen == ({"shipped_low_ratio"} if name.startswith("tradeoff") else {"shipped"})
    if "table5" in name:  # U = K/2 at every K
        assert all(c.scenario.offload.max_offload * 2 == c.scenario.gds.count for c in cfgs)
    if "fig3" in name:
        assert all(c.train.objective.constraint == "lagrangian" for c in cfgs)
        assert sorted({c.scenario.reward.d_max_m for c in cfgs}) == [100, 200, 400, 600, 800, 1000]
    if name == "paper_table3":  # each variant changes exactly one field of the default
        base = cfgs[0].train
        for c in cfgs[3::3]:
            changed = [
                f"{part}.{f}"
                for part, f in (
                    *(("explore", f) for f in ("tau_xi0", "tau_omega0", "heading_noise_var0", "decay")),
                    *(("optim", f) for f in ("lr_actor", "lr_critic")),
                )
                if getattr(getattr(c.train, part), f) != getattr(getattr(base, part), f)
            ]
            assert len(changed) == 1


def test_plot_a_run_directory_as_the_readme_says(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from marl_uav.training.config import load_run_config
    from marl_uav.training.trainer import train
    from tests.conftest import TINY_TRAIN

    run = train(load_run_config(None, TINY_TRAIN), tmp_path / "run", progress=False)
    assert not (run / "training_curve.png").exists()  # the training loop draws nothing
    assert main(["plot", str(run)]) == 0
    assert (run / "training_curve.png").read_bytes()[:4] == b"\x89PNG"
    # a `marl-uav run` directory: the methods' curves overlaid, in one figure
    assert main(["plot", str(tmp_path), "--out", str(tmp_path / "fig")]) == 0
    assert (tmp_path / "fig" / "training_curve.png").is_file()
    # a run's metrics.json where a sweep's results are expected: one line naming the way out
    capsys.readouterr()
    assert main(["plot", "--results", str(run / "metrics.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"marl-uav plot {run}" in err
