"""Evaluation settings (DESIGN §6): fixed test episodes, so every method sees the same samples."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from marl_uav.schema import ConfigError, check_finite


@dataclass(frozen=True, kw_only=True)
class EvalConfig:
    episodes: int = 200
    """Test episodes per method (the paper: 200)."""
    seed: int = 20260601
    """Seed of the fixed evaluation episode seeds (same for every method and bound)."""
    split: Literal["drl_train", "val", "test"] = "test"
    """Logit-table split the test episodes draw from."""

    def __post_init__(self) -> None:
        check_finite(self, "eval")
        if self.episodes < 1:
            raise ConfigError(f"eval.episodes: must be >= 1, got {self.episodes}")
        if self.seed < 0:
            raise ConfigError(f"eval.seed: must be >= 0, got {self.seed}")
