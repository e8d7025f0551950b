"""Shared fixtures: configs derived from the real default scenario, shrunk, with the synthetic
table (tests never depend on the shipped table's contents unless they say so)."""

from __future__ import annotations

import dataclasses

import pytest

from marl_uav.config import DataConfig, ScenarioConfig


def small_scenario(**sections: object) -> ScenarioConfig:
    """The default scenario with the synthetic table, plus section replacements."""
    base = ScenarioConfig(data=DataConfig(table="synthetic", synthetic_samples=400))
    return dataclasses.replace(base, **sections)  # type: ignore[arg-type]


@pytest.fixture
def scenario() -> ScenarioConfig:
    return small_scenario()
