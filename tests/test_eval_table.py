"""ComparisonTable and aggregation over seeds."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from marl_uav.evaluation import ComparisonTable, aggregate_metrics


def _m(acc: float, **kw: object) -> dict[str, object]:
    base: dict[str, object] = {
        "accuracy": acc,
        "offload_success_ratio_mean": 0.9,
        "d_dev_mean": 100.0,
        "d_dev_max": 150.0,
        "constraint_satisfied_share": 1.0,
        "reward_mean": -10.0,
        "offload_success_ratio_per_gd": [1.0, None, 0.5],
    }
    base.update(kw)
    return base


def test_aggregate_mean_std_and_per_gd_skips_none() -> None:
    agg = aggregate_metrics([_m(0.8), _m(0.9, offload_success_ratio_per_gd=[0.0, None, 1.0]), _m(0.7)])
    assert agg["accuracy"]["mean"] == pytest.approx(0.8) and agg["accuracy"]["n"] == 3
    assert agg["accuracy"]["std"] == pytest.approx(0.1)  # sample std (ddof = 1)
    per = agg["offload_success_ratio_per_gd"]
    assert per[0]["mean"] == pytest.approx(2 / 3) and per[1] == {"mean": None, "std": None, "n": 0}
    assert aggregate_metrics([_m(0.5)])["accuracy"]["std"] == 0.0
    with pytest.raises(ValueError, match="no runs"):
        aggregate_metrics([])


def test_table_markdown_json_and_headroom(tmp_path: Path) -> None:
    t = ComparisonTable(title="K=4")
    t.add("hdrl_moe", [_m(0.85), _m(0.87)])
    t.add("gi", _m(0.80, headroom=0.123))
    t.add("local_only", _m(0.75, offload_success_ratio_mean=None), kind="bound")
    t.add("genie", _m(0.95), kind="bound")
    md = t.to_markdown()
    lines = md.strip().splitlines()
    assert lines[0] == "**K=4**" and len(lines) == 2 + 2 + 4
    assert "| hdrl_moe | 2 | 86.00 ± 1.41 | 55.0 ± 7.1 |" in md  # headroom from the table's bounds
    assert "| gi | 1 | 80.00 | 12.3 |" in md  # a run's own headroom wins
    assert "| *local_only* | 1 | 75.00 | 0.0 | — |" in md
    d = t.to_dict()
    assert [r["name"] for r in d["rows"]] == ["hdrl_moe", "gi", "local_only", "genie"]
    assert d["rows"][0]["cells"]["accuracy"]["mean"] == pytest.approx(0.86)
    path = t.write_json(tmp_path / "sub" / "table.json")
    assert json.loads(path.read_text()) == json.loads(json.dumps(d))
    assert not list((tmp_path / "sub").glob("*.tmp"))


def test_table_rejects_bad_rows() -> None:
    t = ComparisonTable()
    t.add("a", _m(0.5))
    with pytest.raises(ValueError, match="exists already"):
        t.add("a", _m(0.5))
    with pytest.raises(ValueError, match="accuracy"):
        t.add("b", {"reward_mean": 1.0})
    with pytest.raises(ValueError, match="no runs"):
        t.add("c", [])


def test_tables_for_a_terminal_and_for_a_pipe(monkeypatch) -> None:
    """A terminal gets aligned plain text; a pipe (or `--markdown`) the markdown a README pastes."""
    import argparse
    import io

    from marl_uav.cli import build_parser
    from marl_uav.cliargs import wants_markdown

    t = ComparisonTable(title="t")
    t.add("hdrl_moe", {"accuracy": 0.8712, "reward_mean": -17.5})
    t.add("local_only", {"accuracy": 0.792}, kind="bound")
    text = t.to_text().splitlines()
    assert text[0] == "t" and "|" not in t.to_text() and "*" not in t.to_text()
    head, rule, *rows = text[2:]
    assert [r.split()[:4] for r in rows] == [
        ["hdrl_moe", "method", "1", "87.12"],
        ["local_only", "bound", "1", "79.20"],
    ]
    col = head.index("accuracy (%)") + len("accuracy (%)")
    assert all(r[col - 5 : col] in ("87.12", "79.20") for r in rows)  # right-aligned under its header
    assert set(rule) <= {"-", " "}
    assert t.render(True) == t.to_markdown() and t.render(False) == t.to_text()

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr("sys.stdout", io.StringIO())
    assert wants_markdown(argparse.Namespace(markdown=False))  # piped
    monkeypatch.setattr("sys.stdout", Tty())
    assert not wants_markdown(argparse.Namespace(markdown=False))
    assert wants_markdown(argparse.Namespace(markdown=True))
    parser = build_parser()
    assert parser.parse_args(["run", "--markdown"]).markdown
    assert parser.parse_args(["evaluate", "runs/x", "--markdown"]).markdown
