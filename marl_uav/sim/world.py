"""The static part of a scenario, resolved once: geometry, schedule, outcome tables, constants."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from marl_uav.config import ScenarioConfig
from marl_uav.logits.resolve import resolve_table
from marl_uav.logits.synthetic import synthetic_table_bytes
from marl_uav.logits.table import LogitTable
from marl_uav.memory import check_memory
from marl_uav.sim.channel import SHADOWING_MAX_Z, rate_from_distance, rates
from marl_uav.sim.data import Outcomes, gd_pools
from marl_uav.sim.derived import check_derived
from marl_uav.sim.geometry import gd_positions, reference_path
from marl_uav.sim.schedule import Schedule

EXPECTED_LOSS_SPLIT = "drl_train"
"""The table split `reward.inference = expected_errors` is fitted on (the DRL training split)."""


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
        """Resolve `cfg` (and its logit table, unless one is given) into a World; ConfigError if
        a derived quantity (SNR, r_max, rates, reward scale) is not finite and in range."""
        check_derived(cfg)
        if table is None and cfg.data.table == "synthetic":  # its size is the user's: estimate it first
            samples = cfg.data.synthetic_samples
            need = synthetic_table_bytes(samples, len(cfg.offload.nonzero_ratios))
            check_memory(need, "scenario", "the synthetic logit table", f"data.synthetic_samples={samples}")
        if table is None:
            table = resolve_table(
                cfg.data.table,
                ratios=cfg.offload.nonzero_ratios,
                samples=cfg.data.synthetic_samples,
                seed=cfg.seed,
            )
        else:
            if not isinstance(table, LogitTable):
                raise ValueError(
                    f"table: expected a LogitTable (marl_uav.logits.table) or None, got {type(table).__name__}"
                )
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
            pools=gd_pools(
                outcomes.entropy_S,
                cfg.num_gds,
                cfg.data.stream,
                cfg.seed,
                f"logit table {table.source} split {split!r}",
            ),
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
        h = self.cfg.flight.altitude_m
        return float(rate_from_distance(np.asarray(h or 1.0), self.cfg.channel, h))

    @property
    def rate_bound(self) -> float:
        """The largest rate any slot can deliver (bit/s): `max_rate`, or with shadowing the rate
        straight above a GD at the most favourable draw (−`SHADOWING_MAX_Z`·σ dB): the upper
        bound the observation spaces declare for rates / r_max."""
        sigma = self.cfg.channel.shadowing_db
        if sigma == 0.0:
            return self.max_rate
        h = self.cfg.flight.altitude_m
        return float(
            rate_from_distance(np.asarray(h or 1.0), self.cfg.channel, h, np.asarray(-SHADOWING_MAX_Z * sigma))
        )

    @property
    def max_window_slots(self) -> int:
        return self.cfg.timing.n_sync - self.cfg.timing.n_local

    @cached_property
    def loss_SO(self) -> np.ndarray:
        """(S, O) the loss the reward charges each sample's answer options
        (`reward.inference`; `Outcomes.loss_SO`), resolved once. `expected_errors` is fitted on
        the table's training split (`EXPECTED_LOSS_SPLIT`) whatever split the world reads, so no
        validation or test label enters a reward."""
        inference = self.cfg.reward.inference
        fit = None
        if inference == "expected_errors":
            fit = (
                self.outcomes
                if self.split == EXPECTED_LOSS_SPLIT
                else Outcomes.from_split(self.table.split(EXPECTED_LOSS_SPLIT), self.cfg.reward.ce_floor)
            )
        return self.outcomes.loss_SO(inference, fit)

    @cached_property
    def hot(self) -> HotConstants:
        """Constants of the per-slot functions, resolved once (speed at small B: no config
        property chains or tuple→array conversions inside `advance`/`observation`)."""
        return HotConstants.of(self)


def slot_rates(world: World, q_B2: np.ndarray, slot: int, shadow_db_BNK: np.ndarray | None) -> np.ndarray:
    """(B, K) rates (bit/s) with the UAV at q in slot `slot` (its shadowing, if any): what
    `advance` delivers. The general path of every model; `advance` and the observation vectors
    take `rates_fast` instead for free space without shadowing (`HotConstants.fast_channel`)."""
    shadow = None if shadow_db_BNK is None else shadow_db_BNK[:, min(slot, world.num_slots - 1)]
    return rates(q_B2, world.gd_xy_K2, world.cfg.flight.altitude_m, world.cfg.channel, shadow)


@dataclass(frozen=True, eq=False)
class HotConstants:
    """The same values the config properties give, precomputed for the per-slot hot path."""

    num_slots: int
    num_gds: int
    fast_channel: bool
    """Free space without shadowing: the per-slot rates come from `rates_fast`."""
    altitude_sq: float
    snr_at_1m: float
    bandwidth_hz: float
    slot_s: float
    step_m: float
    deviation_weight: float
    payload_bits: float
    end_2: np.ndarray
    center_2: np.ndarray
    half_2: np.ndarray
    max_rate: float
    observe_entropy: bool
    extra_features: bool
    in_window: tuple[bool, ...]
    period_end: tuple[bool, ...]
    period_of: tuple[int, ...]
    ref_xy: tuple[tuple[float, float], ...]
    """q_ref[n] as Python floats (the B = 1 path)."""
    entropy_obs_S: np.ndarray
    """Every sample's observed entropy t / log C clipped to [0, 1], computed once: the same
    elementwise operations `observation` applied to the gathered samples."""

    @classmethod
    def of(cls, world: World) -> HotConstants:
        cfg = world.cfg
        sch = world.schedule
        n = world.num_slots
        return cls(
            num_slots=n,
            num_gds=world.num_gds,
            fast_channel=cfg.channel.model == "free_space" and cfg.channel.shadowing_db == 0.0,
            altitude_sq=cfg.flight.altitude_m**2,
            snr_at_1m=cfg.channel.snr_at_1m,
            bandwidth_hz=cfg.channel.bandwidth_hz,
            slot_s=cfg.flight.slot_s,
            step_m=cfg.flight.step_m,
            deviation_weight=cfg.reward.deviation_weight,
            payload_bits=cfg.offload.payload_bits,
            end_2=world.end_2,
            center_2=np.asarray(cfg.area.center),
            half_2=np.asarray(cfg.area.half_extent),
            max_rate=world.max_rate,
            observe_entropy=cfg.observation.observe_entropy,
            extra_features=cfg.observation.extra_features,
            in_window=tuple(bool(x) for x in sch.in_window_N),
            period_end=tuple(bool(x) for x in sch.is_period_end_N),
            period_of=tuple(sch.period_of(s) for s in range(n)),
            ref_xy=tuple((float(x), float(y)) for x, y in world.ref_xy_N2),
            entropy_obs_S=np.minimum(
                np.maximum(world.outcomes.entropy_S / float(np.log(world.outcomes.num_classes)), 0.0), 1.0
            ),
        )
