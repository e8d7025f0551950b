"""Config schema: strict YAML, overrides, validation messages naming the field (DESIGN §3.3)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
from pathlib import Path

import pytest

import marl_uav.config as config_module
from marl_uav.config import ScenarioConfig, load_scenario
from marl_uav.schema import ConfigError, dump_yaml, from_dict, to_dict


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["offload.max_offload=5"], r"offload.max_offload: U = 5 exceeds gds.count K = 4"),
        (["timing.n_local=4"], r"timing.n_local: need 0 <= n_local < n_sync \(4\), got 4"),
        (["flight.num_slots=3"], r"flight.num_slots: N = 3 does not cover one sync period"),
        (["offload.ratios=[0.0, 0.4, 0.2]"], r"offload.ratios: Ω must be strictly increasing"),
        (["offload.ratios=[0.2, 0.4]"], r"offload.ratios: Ω must start with 0"),
        (["offload.ratios=[0.0, 1.5]"], r"offload.ratios: every ratio must lie in \[0, 1\]"),
        (["flight.speed_mps=0"], r"flight.speed_mps: must be > 0"),
        (["flight.mission_s=-1"], r"flight.mission_s: must be > 0"),
        (["reward.d_max_m=0"], r"reward.d_max_m: must be > 0"),
        (["reward.deviation_weight=-1"], r"reward.deviation_weight: λ must be >= 0"),
        (["gds.positions=[[0, 0]]"], r"gds.positions: 1 positions given for gds.count=4"),
        (["flight.num_slots=4.5"], r"flight.num_slots: expected an integer"),
        (["data.stream=shuffled"], r"data.stream: 'shuffled' is not one of \['iid', 'non_iid'\]"),
        (["offload.payload_bits=.nan"], r"offload.payload_bits: expected a finite number, got nan"),
    ],
)
def test_bad_config_names_the_field(overrides: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_scenario(overrides=overrides)


def test_unknown_yaml_key_is_an_error_naming_it(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("flight:\n  speed_mps: 30\n  sped: 40\n")
    with pytest.raises(ConfigError, match=r"unknown config key\(s\) flight.sped"):
        load_scenario(p)
    p.write_text("channel_model: foo\n")
    with pytest.raises(ConfigError, match="unknown config key.*channel_model"):
        load_scenario(p)


def test_yaml_roundtrip_and_overrides(tmp_path: Path) -> None:
    cfg = load_scenario(
        overrides=[
            "gds.count=8",
            "offload.max_offload=3",
            "path.kind=waypoints",
            "path.waypoints=[[0, 500], [300, 500]]",
        ]
    )
    assert cfg.num_gds == 8 and cfg.offload.max_offload == 3
    assert cfg.path.waypoints == ((0.0, 500.0), (300.0, 500.0))
    p = tmp_path / "resolved.yaml"
    dump_yaml(cfg, p)
    assert load_scenario(p) == cfg
    assert from_dict(ScenarioConfig, to_dict(cfg)) == cfg


def test_shipped_scenario_files_load() -> None:
    root = Path(__file__).resolve().parents[1] / "configs" / "scenario"
    files = sorted(root.glob("*.yaml"))
    if not files:
        pytest.skip("no scenario files yet")
    for f in files:
        cfg = load_scenario(f)
        assert cfg.offload.max_offload <= cfg.num_gds


def test_exponent_without_a_dot_is_a_number_and_words_are_not() -> None:
    assert load_scenario(overrides=["offload.payload_bits=4e7"]).offload.payload_bits == 4e7
    with pytest.raises(ConfigError, match="offload.payload_bits: expected a number, got 'lots'"):
        load_scenario(overrides=["offload.payload_bits=lots"])


def test_paper_defaults() -> None:
    cfg = ScenarioConfig()
    assert (cfg.num_gds, cfg.offload.max_offload, cfg.flight.num_slots, cfg.timing.n_sync) == (4, 2, 48, 4)
    assert cfg.offload.ratios == (0.0, 0.2, 0.4, 0.55)
    assert cfg.flight.slot_s == 1.25
    assert cfg.reward.d_max_m == 800.0


def test_configs_are_frozen() -> None:
    cfg = ScenarioConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 4  # type: ignore[misc]


def test_every_config_field_has_an_attribute_docstring() -> None:
    tree = ast.parse(inspect.getsource(config_module))
    missing = []
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name.endswith("Config"):
            body = node.body
            for i, stmt in enumerate(body):
                if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                    nxt = body[i + 1] if i + 1 < len(body) else None
                    is_doc = isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant)
                    sub = stmt.annotation
                    nested = isinstance(sub, ast.Name) and sub.id.endswith("Config")
                    if not is_doc and not nested:
                        missing.append(f"{node.name}.{stmt.target.id}")
    assert not missing, f"fields without a docstring: {missing}"


def test_unknown_keys_suggest_the_near_one_and_the_wrong_kind_of_yaml_is_named() -> None:
    from marl_uav.training.config import load_run_config

    with pytest.raises(
        ConfigError, match=r"^unknown config key\(s\) train\.episods \(did you mean train\.episodes\?\)$"
    ):
        load_run_config(None, ["train.episods=5"])
    with pytest.raises(ConfigError, match="train.zzzq; TrainConfig accepts: "):  # nothing near: the list
        load_run_config(None, ["train.zzzq=5"])
    root = Path(__file__).resolve().parents[1]
    with pytest.raises(ConfigError, match="this is a scenario file .* not a run config"):
        load_run_config(root / "configs" / "scenario" / "tradeoff.yaml")
    with pytest.raises(ConfigError, match="this is a run config .* not a scenario file"):
        load_scenario(root / "configs" / "tradeoff.yaml")


# -- one spelling of a --set key everywhere: section.key -------------------------------------------
def test_scenario_keys_full_and_short_spelling() -> None:
    notes: list[str] = []
    out = config_module.scenario_keys(["scenario.gds.count=3", "gds.count=5", "train.episodes=2"], notes.append)
    assert out == ["gds.count=3", "gds.count=5", "train.episodes=2"]
    assert notes == ["--set gds.count=5: the full spelling is scenario.gds.count=5 (the short form still works)"]
    full = load_scenario(overrides=["scenario.gds.count=3", "scenario.data.table=synthetic"])
    assert full == load_scenario(overrides=["gds.count=3", "data.table=synthetic"])
    assert full.num_gds == 3 and full.data.table == "synthetic"


def test_run_keys_give_a_short_scenario_key_its_section() -> None:
    from marl_uav.training.config import load_run_config

    notes: list[str] = []
    out = config_module.run_keys(["gds.count=3", "scenario.offload.max_offload=1", "train.episodes=2"], notes.append)
    assert out == ["scenario.gds.count=3", "scenario.offload.max_offload=1", "train.episodes=2"]
    assert len(notes) == 1 and "scenario.gds.count=3" in notes[0]
    assert load_run_config(None, out).scenario.num_gds == 3


def test_env_overrides_take_the_full_spelling_and_note_the_short() -> None:
    import warnings

    import marl_uav

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the full spelling: no note
        env = marl_uav.env(overrides=["scenario.data.table=synthetic", "scenario.gds.count=3"])
    assert env.unwrapped.world.num_gds == 3
    with pytest.warns(UserWarning, match=r"the full spelling is scenario\.data\.table=synthetic"):
        marl_uav.env(overrides=["data.table=synthetic"])


@pytest.mark.parametrize("short", [False, True])
def test_every_scenario_taking_command_takes_section_key(tmp_path: Path, capsys, short: bool) -> None:
    """`marl-uav scenario`, `bounds` and `train` (through `config`'s validation) load the same
    scenario from `scenario.gds.count=3`; the short form prints one `warning:` line naming it."""
    from marl_uav.cli import main

    keys = ["gds.count=3", "offload.max_offload=1"]
    sets = [x for k in keys for x in ("--set", k if short else f"scenario.{k}")]
    assert main(["scenario", *sets, "--out", str(tmp_path / "s.png")]) == 0
    out = capsys.readouterr()
    assert "GD 2:" in out.out and "GD 3:" not in out.out
    warned = [ln for ln in out.err.splitlines() if ln.startswith("warning:")]
    assert len(warned) == (2 if short else 0)
    if short:
        assert "the full spelling is scenario.gds.count=3" in warned[0]
    assert main(["train", *sets, "--set", "train.episodes=0", "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert "train.loop.episodes" in err and "gds.count" not in err.split("error:")[-1]  # got past the scenario keys
