"""`marl-uav report`: a sweep folder as docs/results/<experiment>.{json,md}."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from marl_uav.cli import main
from marl_uav.experiments.config import GridAxis
from marl_uav.experiments.report import CACHE, FLIGHT_ROWS, convergence_episode, identical_runs, write_report
from marl_uav.experiments.runner import run_sweep

from .test_experiments import _exp, fake_load, fake_train


def test_convergence_episode_finds_the_95_percent_point() -> None:
    r = np.concatenate([np.zeros(200), np.linspace(0.0, 1.0, 1000), np.ones(800)])
    e = convergence_episode(r)
    # The 100-episode mean reaches 0.95 when its window ends 50 episodes past the ramp's 0.95 point.
    assert e is not None and abs(e - (200 + 950 + 49)) <= 1
    assert convergence_episode(r[::-1]) is None  # a falling curve never converges upward
    assert convergence_episode(r[:400]) is None  # too short for the first window and the final 500
    step = np.concatenate([np.zeros(1000), np.ones(1000)])
    assert convergence_episode(step) == 1000 + 95 - 1


@pytest.mark.slow
def test_report_adds_the_flight_references_and_the_paper(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exp = _exp(
        name="paper_fig3",
        seeds=(0, 1),
        grid=(GridAxis(key="scenario.reward.d_max_m", values=(800.0, 60.0)),),
        methods=("hdrl_moe", "gi"),
    )
    sweep = tmp_path / "sweep"
    run_sweep(exp, sweep, train_fn=fake_train, load_fn=fake_load, progress=False)
    path = write_report(sweep, tmp_path / "docs")
    data = json.loads(path.read_text())
    assert data["runs_finished"] == data["runs_planned"] == 8
    assert [g["label"] for g in data["groups"]] == ["d_max_m=800.0", "d_max_m=60.0"]
    acc = [{r["name"]: r["cells"]["accuracy"]["mean"] for r in g["table"]["rows"]} for g in data["groups"]]
    assert all({*FLIGHT_ROWS, "bayes_foresight", "genie", "hdrl_moe", "gi"} <= set(a) for a in acc)
    assert all("trajectory_bound" not in a for a in acc)
    for a in acc:  # bound ≥ best found ≥ the best fixed flight and the reference path
        assert a["flight_bound"] >= a["best_found_flight"] >= a["best_fixed_flight_bayes"]
        assert a["best_found_flight"] >= a["bayes_foresight"]
    assert acc[0]["flight_bound"] >= acc[1]["flight_bound"]  # a looser d_max never lowers the bound
    assert all(set(g["flight_references"]["fixed_flights"]) == set(FLIGHT_ROWS[2:]) for g in data["groups"])
    assert data["paper"]["table4"]["rows"]["gi"][-1] == 95.62
    seed0 = [r for r in data["runs"] if r["seed"] == 0]
    assert seed0 and all(len(r["flights"]) == 3 for r in seed0)
    assert all("flights" not in r for r in data["runs"] if r["seed"] == 1)
    md = (tmp_path / "docs" / "paper_fig3.md").read_text()
    assert "HDRL-MoE minus each method" in md and "| − gi |" in md and "| best_found_flight |" in md
    # The references are cached: a second report reads them back instead of searching again.
    cache = json.loads((sweep / CACHE).read_text())
    assert len(cache) == 2
    for v in cache.values():
        v["rows"]["flight_bound"]["accuracy"] = 0.5
    (sweep / CACHE).write_text(json.dumps(cache))
    again = json.loads(write_report(sweep, tmp_path / "docs2").read_text())
    bound = [next(r for r in g["table"]["rows"] if r["name"] == "flight_bound") for g in again["groups"]]
    assert [r["cells"]["accuracy"]["mean"] for r in bound] == [0.5, 0.5]
    assert main(["report", "--sweep", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")]) == 2
    assert "not a sweep folder" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def _report(tmp_path: Path, name: str, **kw: object) -> dict:
    sweep = tmp_path / name
    run_sweep(_exp(name=name, **kw), sweep, train_fn=fake_train, load_fn=fake_load, progress=False)
    return json.loads(write_report(sweep, tmp_path / "docs", bounds=False).read_text())


def test_section_v_figures_and_tables_draw_what_the_reports_hold(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from marl_uav.experiments import section_v as sv

    fig3 = _report(
        tmp_path,
        "paper_fig3",
        methods=("hdrl_moe", "gi"),
        seeds=(0, 1),
        grid=(GridAxis(key="scenario.reward.d_max_m", values=(800.0, 60.0)),),
    )
    fig = sv.fig3([fig3])
    lines = fig.axes[0].get_lines()
    assert fig.axes[0].get_xlabel() == "d_max (km)" and len(lines) >= 2
    t4 = sv.table4(fig3, "d_max_m=800")
    gi = next(r for r in fig3["groups"][0]["table"]["rows"] if r["name"] == "gi")
    mean = gi["aggregate"]["offload_success_ratio_mean"]["mean"]
    assert "| gi |" in t4 and f"{100 * mean:.2f}" in t4 and "(95.62)" not in t4  # K = 3 here: no paper column
    t5 = _report(
        tmp_path,
        "paper_table5",
        methods=("hdrl_moe", "hdrl"),
        seeds=(0,),
        grid=(),
        variants=(
            {"scenario.gds.count": 2, "scenario.offload.max_offload": 1},
            {"scenario.gds.count": 4, "scenario.offload.max_offload": 2},
        ),
    )
    md = sv.table5([t5])
    assert "K = 2" in md and "K = 4" in md and "(82.03)" in md and "(+1.42)" in md
    acc = {(r["method"], r["grid"]["scenario.gds.count"]): 100 * r["metrics"]["accuracy"] for r in t5["runs"]}
    assert f"{acc['hdrl_moe', 4] - acc['hdrl', 4]:+.2f}" in md.splitlines()[-1]
    t3 = _report(
        tmp_path, "paper_table3", methods=("hdrl_moe",), seeds=(0,), grid=(), variants=({}, {"train.decay": 0.99})
    )
    md3 = sv.table3(t3)
    assert "decay = 0.99" in md3 and "83.42" in md3 and "-0.20" in md3
    assert set(sv.load_reports(tmp_path / "docs")) == {"paper_fig3", "paper_table5", "paper_table3"}


def test_claim_verdicts_follow_their_stated_rules(tmp_path: Path) -> None:
    from marl_uav.experiments.claims import claims, claims_markdown, gap_verdict, growth_verdict

    def g(mean: float, std: float) -> dict:
        return {"mean": mean, "std": std, "n": 3}

    assert gap_verdict(g(0.5, 0.2)) == "reproduced" and gap_verdict(g(0.1, 0.2)) == "partly"
    assert gap_verdict(g(-0.1, 0.05)) == "refuted" and gap_verdict(None) == "not run"
    assert growth_verdict(g(0.1, 0.1), g(0.5, 0.1)) == "reproduced"
    assert growth_verdict(g(0.1, 0.2), g(0.3, 0.2)) == "partly"
    assert growth_verdict(g(0.3, 0.1), g(0.1, 0.1)) == "refuted"
    # Fake runs: HDRL-MoE and GI share one team per seed (fake_load), so their gap is exactly 0:
    # refuted, whatever the paper says; FT's deterministic follower is flat in d_max.
    f3 = _report(
        tmp_path,
        "paper_fig3",
        methods=("hdrl_moe", "gi", "ft"),
        seeds=(0, 1),
        grid=(GridAxis(key="scenario.reward.d_max_m", values=(600, 800)),),
    )
    rows = {r["claim"]: r for r in claims({"paper_fig3": f3}, scenarios=("paper",))}
    gi = rows["HDRL-MoE over GI at 0.8 km"]
    assert gi["verdict"] == "refuted" and gi["ours"].startswith("+0.00 ± 0.00") and gi["paper"] == "+4.32"
    assert rows["FT flat in d_max (range over 0.4–1.0 km)"]["verdict"] == "reproduced"
    assert rows["HDRL-MoE over HDRL (up to)"]["verdict"] == "not run"  # no HDRL runs
    assert "routing" in gi["bound"] and "| **refuted** |" in claims_markdown(list(rows.values()))


def test_table3_claim_checks_the_default_against_every_setting_by_seed(tmp_path: Path) -> None:
    from marl_uav.experiments.claims import claims, table3_gaps, table3_verdict

    def run(seed: int, acc: float, **grid: float) -> dict:
        return {"method": "hdrl_moe", "seed": seed, "grid": grid, "metrics": {"accuracy": acc}}

    default = [run(0, 0.870), run(1, 0.872)]
    # decay: the default is ahead on both seeds by 0.5 and 0.7 points; lr: −0.3 and −0.1, behind in mean.
    rep = {
        "runs": [
            *default,
            run(0, 0.865, **{"train.decay": 0.99}),
            run(1, 0.865, **{"train.decay": 0.99}),
            run(0, 0.873, **{"train.lr_actor": 1e-3}),
            run(1, 0.873, **{"train.lr_actor": 1e-3}),
        ],
        "groups": [],
    }
    gaps = {k: g for k, _, g in table3_gaps(rep)}
    assert gaps["train.decay"]["mean"] == pytest.approx(0.6) and gaps["train.decay"]["n"] == 2
    assert gaps["train.lr_actor"]["mean"] == pytest.approx(-0.2)
    assert table3_verdict(table3_gaps(rep)) == "refuted"  # ahead in mean for 1 of 2: not more than half
    rep["runs"] = rep["runs"][:4]
    assert table3_verdict(table3_gaps(rep)) == "reproduced"
    rep["runs"][2]["metrics"]["accuracy"] = 0.8715  # seed 0's gap now −0.15: mean +0.28 < std 0.60
    assert table3_verdict(table3_gaps(rep)) == "partly"
    assert table3_verdict([]) == "not run"
    # From a real report: the fake trainer ignores hyper-parameters, so every gap is exactly 0.
    t3 = _report(
        tmp_path,
        "paper_table3",
        methods=("hdrl_moe",),
        seeds=(0, 1),
        grid=(),
        variants=({}, {"train.decay": 0.99}, {"train.tau_xi0": 3.0}),
    )
    (row,) = [r for r in claims({"paper_table3": t3}) if r["claim"].startswith("Table III")]
    assert row["verdict"] == "refuted" and "ahead of 0 of 2 settings run" in row["ours"]
    assert row["paper"] == "ahead of 18 of 18 (by 0.20 … 7.07)" and "routing" in row["bound"]


def test_report_claims_cli_writes_the_claims_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _report(
        tmp_path,
        "paper_fig3",
        methods=("hdrl_moe", "gi"),
        seeds=(0,),
        grid=(GridAxis(key="scenario.reward.d_max_m", values=(800,)),),
    )
    assert main(["report", "--claims", "--out", str(tmp_path / "docs")]) == 0
    text = (tmp_path / "docs" / "claims.md").read_text()
    assert "| [paper_fig3](paper_fig3.md) | 2 of 2 |" in text and "HDRL-MoE over GI at 0.8 km" in text
    assert main(["report", "--claims", "--out", str(tmp_path / "empty")]) == 2
    assert "no report JSON" in capsys.readouterr().err
    assert main(["report", "--out", str(tmp_path / "docs")]) == 2


def test_a_sweep_run_in_parts_is_reported_against_the_whole_plan(tmp_path: Path) -> None:
    """A sweep run a grid point at a time (each part a restricted copy of the experiment into the
    same folder) is reported against the full experiment file: every finished group, the full
    planned count."""
    import yaml

    full = _exp(
        name="paper_fig3",
        methods=("gi",),
        seeds=(0,),
        grid=(GridAxis(key="scenario.reward.d_max_m", values=(800, 60)),),
    )
    part = _exp(
        name="paper_fig3", methods=("gi",), seeds=(0,), grid=(GridAxis(key="scenario.reward.d_max_m", values=(800,)),)
    )
    run_sweep(part, tmp_path / "s", train_fn=fake_train, load_fn=fake_load, progress=False)
    f = tmp_path / "paper_fig3.yaml"
    from marl_uav.schema import to_dict

    f.write_text(yaml.safe_dump(to_dict(full)))
    data = json.loads(write_report(tmp_path / "s", tmp_path / "d", bounds=False, experiment=f).read_text())
    assert (data["runs_finished"], data["runs_planned"]) == (1, 2)
    assert [g["label"] for g in data["groups"]] == ["d_max_m=800"]
    own = json.loads(write_report(tmp_path / "s", tmp_path / "e", bounds=False).read_text())
    assert own["runs_planned"] == 1


def test_report_says_which_runs_are_bit_identical_across_grid_points(tmp_path: Path) -> None:
    """A run whose parameter hash equals its seed's run at the first grid point is counted as the
    same policy; a different hash, or none logged, is not."""

    def hashed_train(cfg: Any, out_dir: Path, *, resume: bool = True, progress: bool = False) -> Path:
        out = fake_train(cfg, out_dir)
        tight = cfg.scenario.reward.d_max_m < 100 and (cfg.method == "gi" or cfg.train.loop.seed == 1)
        h = f"{cfg.method}-{cfg.train.loop.seed}" + ("-tight" if tight else "")
        (out / "metrics.json").write_text(json.dumps({"training": {"parameter_hash": h}}))
        return out

    exp = _exp(
        name="paper_fig3",
        seeds=(0, 1),
        methods=("ft", "gi"),
        grid=(GridAxis(key="scenario.reward.d_max_m", values=(800.0, 400.0, 60.0)),),
    )
    run_sweep(exp, tmp_path / "s", train_fn=hashed_train, load_fn=fake_load, progress=False)
    data = json.loads(write_report(tmp_path / "s", tmp_path / "d", bounds=False).read_text())
    same = identical_runs(data)
    assert same == {
        "ft": {"d_max_m=400.0": {0: True, 1: True}, "d_max_m=60.0": {0: True, 1: False}},
        "gi": {"d_max_m=400.0": {0: True, 1: True}, "d_max_m=60.0": {0: False, 1: False}},
    }
    md = (tmp_path / "d" / "paper_fig3.md").read_text()
    assert "| ft | 2 of 2 | 1 of 2 |" in md and "| gi | 2 of 2 | 0 of 2 |" in md
    # Every hash different: no table (the settings trained different policies).
    for r in data["runs"]:
        r["training"]["parameter_hash"] += r["group"]
    assert not any(any(s.values()) for per in identical_runs(data).values() for s in per.values())
    from marl_uav.experiments.report import report_markdown

    assert "bit for bit" not in report_markdown(data)
