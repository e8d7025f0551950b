"""The static part of a scenario, resolved once: geometry, schedule, outcome tables, constants."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marl_uav.config import ScenarioConfig
from marl_uav.inference.table import LogitTable, resolve_table
from marl_uav.sim.channel import rate_from_distance
from marl_uav.sim.data import Outcomes, gd_pools
from marl_uav.sim.geometry import gd_positions, reference_path
from marl_uav.sim.schedule import Schedule


@dataclass(frozen=True, eq=False)
class World:
    """Everything about a scenario that does not change within or across episodes."""

    cfg: ScenarioConfig
    split: str
    schedule: Schedule
    gd_xy_K2: np.ndarray
    ref_xy_N2: np.ndarray
    ratios_W: np.ndarray
    """Ω including 0."""
    outcomes: Outcomes
    pools: list[np.ndarray]
    table: LogitTable

    @classmethod
    def build(cls, cfg: ScenarioConfig, table: LogitTable | None = None, split: str | None = None) -> World:
        """Resolve `cfg` (and its logit table, unless one is given) into a World."""
        if table is None:
            table = resolve_table(
                cfg.data.table,
                ratios=cfg.offload.nonzero_ratios,
                samples=cfg.data.synthetic_samples,
                seed=cfg.seed,
            )
        else:
            table.check_ratios(cfg.offload.nonzero_ratios)
        split = split or cfg.data.split
        outcomes = Outcomes.from_split(table.split(split), cfg.reward.ce_floor)
        return cls(
            cfg=cfg,
            split=split,
            schedule=Schedule(cfg.flight.num_slots, cfg.timing.n_sync, cfg.timing.n_local, cfg.num_gds),
            gd_xy_K2=gd_positions(cfg),
            ref_xy_N2=reference_path(cfg),
            ratios_W=np.asarray(cfg.offload.ratios, dtype=np.float64),
            outcomes=outcomes,
            pools=gd_pools(outcomes.entropy_S, cfg.num_gds, cfg.data.stream, cfg.seed),
            table=table,
        )

    # Constants used every slot, named once.
    @property
    def num_gds(self) -> int:
        return self.cfg.num_gds

    @property
    def num_slots(self) -> int:
        return self.cfg.flight.num_slots

    @property
    def start_2(self) -> np.ndarray:
        return np.asarray(self.cfg.flight.start, dtype=np.float64)

    @property
    def end_2(self) -> np.ndarray:
        return np.asarray(self.cfg.flight.end, dtype=np.float64)

    @property
    def max_rate(self) -> float:
        """Rate with the UAV straight above a GD (bit/s): the normaliser of rate features."""
        return float(rate_from_distance(np.asarray(self.cfg.flight.altitude_m or 1.0), self.cfg.channel))

    @property
    def max_window_slots(self) -> int:
        return self.cfg.timing.n_sync - self.cfg.timing.n_local
