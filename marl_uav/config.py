"""The scenario schema: typed, frozen, documented dataclasses (paper §II–III, defaults §V-A).

Every default here is the paper's value unless its docstring says **(ours)**: those are values
the paper leaves open, chosen by us, with the reason next to them. dB/dBm are converted to
linear units once, here, as properties. Validation lives in `__post_init__` and names the
field. YAML files under `configs/scenario/` hold values only; `load_scenario` reads them
strictly (unknown keys are errors).

Never mutate a config: use `dataclasses.replace`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Literal

from marl_uav.schema import ConfigError, check_finite, from_dict, load, read_yaml

Point = tuple[float, float]


def db_to_linear(db: float) -> float:
    """Power ratio in dB -> linear."""
    return 10.0 ** (db / 10.0)


def dbm_to_watt(dbm: float) -> float:
    """Power in dBm -> watts."""
    return 10.0 ** ((dbm - 30.0) / 10.0)


MAX_GDS = 1024
"""The most GDs a scenario may have (observations, tables and candidate sets grow with K; the
paper has 4)."""
MAX_SLOTS = 100_000
"""The most slots a mission may have (every per-slot array and the replay grow with N; the
paper has 48)."""


def _finite(where: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ConfigError(f"{where}: {v!r} is not a finite number")


@dataclass(frozen=True, kw_only=True)
class AreaConfig:
    """The service area, metres. **(ours)** placement of the paper's 1 km × 1 km square: the
    reference circle (centre (0, 300), radius 150) lies inside it and the start point (0, 0) on
    its lower edge."""

    x_min: float = -500.0
    """West edge (m)."""
    x_max: float = 500.0
    """East edge (m)."""
    y_min: float = 0.0
    """South edge (m)."""
    y_max: float = 1000.0
    """North edge (m)."""

    def __post_init__(self) -> None:
        _finite("area", self.x_min, self.x_max, self.y_min, self.y_max)
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise ConfigError(
                f"area: need x_max > x_min and y_max > y_min, got x=[{self.x_min}, {self.x_max}] "
                f"y=[{self.y_min}, {self.y_max}]"
            )

    @property
    def center(self) -> Point:
        return ((self.x_min + self.x_max) / 2, (self.y_min + self.y_max) / 2)

    @property
    def half_extent(self) -> Point:
        return ((self.x_max - self.x_min) / 2, (self.y_max - self.y_min) / 2)

    def contains(self, p: Point) -> bool:
        return self.x_min <= p[0] <= self.x_max and self.y_min <= p[1] <= self.y_max


@dataclass(frozen=True, kw_only=True)
class GDConfig:
    """Ground devices: static, placed uniformly at random in the area by `ScenarioConfig.seed`,
    or given explicitly."""

    count: int = 4
    """K, the number of GDs (paper default 4)."""
    positions: tuple[Point, ...] | None = None
    """Explicit (x, y) positions in metres, one per GD; None = uniform random placement."""

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ConfigError(f"gds.count: need at least 1 GD, got {self.count}")
        if self.count > MAX_GDS:
            raise ConfigError(f"gds.count: {self.count} exceeds the documented maximum {MAX_GDS} GDs")
        if self.positions is not None:
            if len(self.positions) != self.count:
                raise ConfigError(f"gds.positions: {len(self.positions)} positions given for gds.count={self.count}")
            for p in self.positions:
                _finite("gds.positions", *p)


@dataclass(frozen=True, kw_only=True)
class FlightConfig:
    """UAV flight and mission timing (paper §II-A, §V-A)."""

    altitude_m: float = 100.0
    """H, fixed cruise altitude (m)."""
    speed_mps: float = 30.0
    """v, constant horizontal speed (m/s)."""
    mission_s: float = 60.0
    """T, the mission cycle (s)."""
    num_slots: int = 48
    """N, slots per mission; Δt = T/N."""
    start: Point = (0.0, 0.0)
    """q[1], the departure point (m)."""
    end: Point = (0.0, 0.0)
    """q[N], the destination (m)."""

    def __post_init__(self) -> None:
        _finite("flight", self.altitude_m, self.speed_mps, self.mission_s, *self.start, *self.end)
        if self.speed_mps <= 0:
            raise ConfigError(f"flight.speed_mps: must be > 0, got {self.speed_mps}")
        if self.mission_s <= 0:
            raise ConfigError(f"flight.mission_s: must be > 0, got {self.mission_s}")
        if self.num_slots < 2:
            raise ConfigError(f"flight.num_slots: need at least 2 slots, got {self.num_slots}")
        if self.num_slots > MAX_SLOTS:
            raise ConfigError(f"flight.num_slots: {self.num_slots} exceeds the documented maximum {MAX_SLOTS} slots")
        if self.altitude_m < 0:
            raise ConfigError(f"flight.altitude_m: must be >= 0, got {self.altitude_m}")

    @property
    def slot_s(self) -> float:
        """Δt = T / N (s)."""
        return self.mission_s / self.num_slots

    @property
    def step_m(self) -> float:
        """Distance flown per slot, v·Δt (m)."""
        return self.speed_mps * self.slot_s


@dataclass(frozen=True, kw_only=True)
class PathConfig:
    """The LAE duty's reference path. **(ours)** checkpoints q_ref[1..N]: start → (nearest
    circle point → one full counter-clockwise loop | the waypoints in order) → end, resampled at
    uniform arc length to N points, so q_ref[1] = start and q_ref[N] = end. A route longer than
    the flyable distance (speed · slot · (N − 1)) is accepted on purpose: the UAV cannot follow it
    and the deviation term measures by how much (the shrunk test scenarios are such routes)."""

    kind: Literal["circle", "waypoints"] = "circle"
    """`circle` (the paper's duty) or `waypoints` (a patrol route)."""
    center: Point = (0.0, 300.0)
    """Circle centre (m)."""
    radius_m: float = 150.0
    """Circle radius (m)."""
    waypoints: tuple[Point, ...] = ()
    """Patrol checkpoints visited in order between start and end (kind = waypoints)."""

    def __post_init__(self) -> None:
        if self.kind == "circle":
            _finite("path", self.radius_m, *self.center)
            if self.radius_m <= 0:
                raise ConfigError(f"path.radius_m: must be > 0, got {self.radius_m}")
        else:
            if not self.waypoints:
                raise ConfigError("path.waypoints: kind=waypoints needs at least one waypoint")
            for p in self.waypoints:
                _finite("path.waypoints", *p)


ChannelModel = Literal["free_space", "log_distance", "al_hourani"]
Environment = Literal["suburban", "urban", "dense_urban", "high_rise_urban"]


@dataclass(frozen=True, kw_only=True)
class ChannelConfig:
    """Uplink: orthogonal channels, rate B log2(1 + SNR) (paper §II-D), with the path loss of
    `model` (each model's formula and source: `marl_uav.sim.channel`). dB values are converted
    to linear once, in the properties below."""

    model: ChannelModel = "free_space"
    """Path loss: `free_space` (the paper's, γ = λp/(σ²d²)), `log_distance` (free space up to
    `ref_distance_m`, exponent `path_loss_exponent` beyond) or `al_hourani` (expected
    air-to-ground loss of the probabilistic line-of-sight model in `environment`)."""
    path_loss_exponent: float = 2.0
    """α of `log_distance` (2 = free space; 3–4 for obstructed links)."""
    ref_distance_m: float = 1.0
    """d0 of `log_distance` (m): the loss is free space's up to d0 (d0 = H keeps the SNR
    straight above a GD at its free-space value)."""
    environment: Environment = "urban"
    """ITU-R environment of `al_hourani` (its LoS-probability and excess-loss parameters)."""
    shadowing_db: float = 0.0
    """σ of per-slot log-normal shadowing (dB) drawn from the episode's stream `shadowing`;
    0 = none (nothing is drawn)."""
    bandwidth_hz: float = 1e6
    """B, bandwidth per GD (Hz)."""
    tx_power_dbm: float = 10.0
    """p_k, transmit power (dBm)."""
    ref_gain_db: float = -50.0
    """λ_k, channel gain at the reference distance d0 = 1 m (dB)."""
    noise_dbm: float = -110.0
    """σ², noise power over B (dBm)."""

    def __post_init__(self) -> None:
        _finite(
            "channel",
            self.bandwidth_hz,
            self.tx_power_dbm,
            self.ref_gain_db,
            self.noise_dbm,
            self.path_loss_exponent,
            self.ref_distance_m,
            self.shadowing_db,
        )
        if self.bandwidth_hz <= 0:
            raise ConfigError(f"channel.bandwidth_hz: must be > 0, got {self.bandwidth_hz}")
        if self.path_loss_exponent <= 0:
            raise ConfigError(f"channel.path_loss_exponent: α must be > 0, got {self.path_loss_exponent}")
        if self.ref_distance_m <= 0:
            raise ConfigError(f"channel.ref_distance_m: d0 must be > 0 m, got {self.ref_distance_m}")
        if self.shadowing_db < 0:
            raise ConfigError(f"channel.shadowing_db: σ must be >= 0 dB, got {self.shadowing_db}")

    @property
    def tx_power_w(self) -> float:
        return dbm_to_watt(self.tx_power_dbm)

    @property
    def ref_gain(self) -> float:
        return db_to_linear(self.ref_gain_db)

    @property
    def noise_w(self) -> float:
        return dbm_to_watt(self.noise_dbm)

    @property
    def snr_at_1m(self) -> float:
        """λ p / σ², the SNR at 1 m; γ(d) = snr_at_1m / d²."""
        return self.ref_gain * self.tx_power_w / self.noise_w


@dataclass(frozen=True, kw_only=True)
class TimingConfig:
    """The sync-period schedule (paper §II-B, §II-C)."""

    n_sync: int = 4
    """N_sync, slots per sensing period."""
    n_local: int = 1
    """N_local, slots of local inference before the offloading decision."""

    def __post_init__(self) -> None:
        if self.n_sync < 1:
            raise ConfigError(f"timing.n_sync: must be >= 1, got {self.n_sync}")
        if not 0 <= self.n_local < self.n_sync:
            raise ConfigError(f"timing.n_local: need 0 <= n_local < n_sync ({self.n_sync}), got {self.n_local}")


# Payload calibration (DESIGN §2, ours). With the paper's channel (B = 1 MHz, p = 10 dBm,
# λ = -50 dB, σ² = -110 dBm) a 3-slot window (3.75 s) carries 15-32 Mbit, so a real float32
# ResNet-18 feature (0.2-9 Mbit) would always get through and the trajectory would not matter,
# contradicting the paper's FT result. D = 40 Mbit puts ω = 0.55 (22 Mbit, needs ~5.9 Mbit/s
# ⇒ UAV within ~420 m slant range) out of reach for about half of the (GD, period) pairs along
# the reference path, ω = 0.4 (16 Mbit, ~740 m) for a few and ω = 0.2 (8 Mbit) for none.
# `marl-uav scenario` prints that feasibility table for the active scenario; a test pins it.
DEFAULT_PAYLOAD_BITS = 40e6


@dataclass(frozen=True, kw_only=True)
class OffloadConfig:
    """Offloading: at most U GDs per period, compression ratios Ω, feature payload D."""

    max_offload: int = 2
    """U, the most GDs that offload in one period."""
    ratios: tuple[float, ...] = (0.0, 0.2, 0.4, 0.55)
    """Ω, increasing, starting with 0 (= forgo offloading); larger = more bits, better accuracy."""
    payload_bits: float = DEFAULT_PAYLOAD_BITS
    """D_k, bits of the uncompressed feature; GD k uploads b_k = ω_k·D_k. **(ours)**, see the
    calibration note above `DEFAULT_PAYLOAD_BITS`."""

    def __post_init__(self) -> None:
        if self.max_offload < 1:
            raise ConfigError(f"offload.max_offload: U must be >= 1, got {self.max_offload}")
        r = self.ratios
        if len(r) < 2 or r[0] != 0.0:
            raise ConfigError(f"offload.ratios: Ω must start with 0 and hold a ratio > 0, got {r}")
        if any(not (0.0 <= x <= 1.0) or not math.isfinite(x) for x in r):
            raise ConfigError(f"offload.ratios: every ratio must lie in [0, 1], got {r}")
        if any(b <= a for a, b in zip(r, r[1:])):
            raise ConfigError(f"offload.ratios: Ω must be strictly increasing, got {r}")
        _finite("offload.payload_bits", self.payload_bits)
        if self.payload_bits <= 0:
            raise ConfigError(f"offload.payload_bits: must be > 0, got {self.payload_bits}")

    @property
    def nonzero_ratios(self) -> tuple[float, ...]:
        return self.ratios[1:]


@dataclass(frozen=True, kw_only=True)
class RewardConfig:
    """Reward r[n] = -Σ_k L_k·[n ends a period] - λ·‖q[n] - q_ref[n]‖² (km²) and the constraint,
    with L_k GD k's answer's loss (`inference`: its cross-entropy, the paper's, by default)."""

    deviation_weight: float = 0.05
    """λ ≥ 0 on the squared deviation in km². **(ours)**: the paper gives no value; 0.05 makes
    the deviation term of a 0.8 km-RMS flight (~1.5 per episode) comparable to a few CE points."""
    d_max_m: float = 800.0
    """d_max, the path-deviation requirement d_dev ≤ d_max (m); the paper sweeps 400–1000."""
    ce_floor: float = 1e-7
    """Probability floor inside log for the cross-entropy (float16 tables can hold exact 0)."""
    inference: Literal["cross_entropy", "errors", "expected_errors"] = "cross_entropy"
    """What a period charges each GD's answer: `cross_entropy` (the paper's eq. (8): −log p_y);
    **ours**: `errors` — 1 for a wrong answer, 0 for a right one, so the return counts the
    accuracy the results report; `expected_errors` — 1 − P(the answer is right | the sample's
    local entropy), the option's error rate over the training split's samples in the same
    entropy bin (`sim.data.expected_correct`): the expectation of `errors` given what a policy
    observes of the sample, with less variance. Cross-entropy also rewards confidence; on the
    shipped low-ratio table its training split ranks ω = 0.02 above ω = 0.04 (mean CE 0.387 <
    0.390) though 0.04 answers 0.9 points more samples correctly, so a learner of the paper's
    reward takes the smaller ratio (docs/results/reward_alignment.md)."""

    def __post_init__(self) -> None:
        _finite("reward", self.deviation_weight, self.d_max_m, self.ce_floor)
        if self.inference not in ("cross_entropy", "errors", "expected_errors"):
            raise ConfigError(
                f"reward.inference: expected cross_entropy, errors or expected_errors, got {self.inference!r}"
            )
        if self.deviation_weight < 0:
            raise ConfigError(f"reward.deviation_weight: λ must be >= 0, got {self.deviation_weight}")
        if self.d_max_m <= 0:
            raise ConfigError(f"reward.d_max_m: must be > 0, got {self.d_max_m}")
        if not 0 < self.ce_floor < 1e-2:
            raise ConfigError(f"reward.ce_floor: must be in (0, 0.01), got {self.ce_floor}")


@dataclass(frozen=True, kw_only=True)
class DataConfig:
    """Where the inference outcomes come from and how GDs draw samples."""

    table: str = "shipped"
    """Logit table: `shipped` (the packaged Fashion-MNIST table), `synthetic` (tests only), or a
    path to a `.npz` table built by `marl-uav prepare`."""
    stream: Literal["iid", "non_iid"] = "iid"
    """IID: the split shuffled and evenly partitioned over GDs. non_iid (§V-D): sorted by local
    entropy, descending, cut into K contiguous parts, GD 0 hardest."""
    split: Literal["drl_train", "val", "test"] = "drl_train"
    """The table split episodes draw from (training uses drl_train, evaluation test)."""
    synthetic_samples: int = 2000
    """Samples per split of the synthetic table (only for table = synthetic)."""

    def __post_init__(self) -> None:
        if not self.table:
            raise ConfigError("data.table: empty; use shipped, synthetic or a path")
        if self.synthetic_samples < 1:
            raise ConfigError(f"data.synthetic_samples: must be >= 1, got {self.synthetic_samples}")


@dataclass(frozen=True, kw_only=True)
class ObservationConfig:
    """What agents observe."""

    observe_entropy: bool = True
    """Include the local entropies t_k (False = HDRL-UE: they are zeroed)."""
    extra_features: bool = False
    """Append per-GD normalised rates and GD positions relative to the UAV."""
    outlook: bool = False
    """**(ours)** Append each GD's channel outlook for the current period: what its upload
    window would carry if the UAV keeps to its duty (reference) path, from the mean channel
    (no shadowing draw), so it is causal — the UAV's duty is known in advance, its future flight
    is not. Two columns per GD: cap / (cap + ω_max·D) (the window's capacity, squashed to
    [0, 1) without clipping) and the largest ratio whose payload fits, over ω_max
    (`marl_uav.sim.observe.duty_outlook`). What `bayes_foresight` on the reference path knows
    and greedy does not."""
    outlook_of: Literal["duty", "flight", "plan"] = "duty"
    """**(ours)** Whose flight the outlook assumes. `duty`: the reference path (above; one value
    per period, whatever the UAV does). `flight`: the UAV keeps its *current offset* from the
    reference path over the period's window — the window slots' checkpoints shifted by
    q[n] − ref[n] (`marl_uav.sim.observe.flight_outlook`). Still causal (it reads the UAV's own
    position now and its known duty), it equals `duty` on the path, and it follows the UAV when it
    leaves it: flying toward a GD raises that GD's outlook and, with `train.expert_mask=outlook`,
    unlocks the ratios that then fit; flying away shrinks it, so the mask keeps the uploads that
    still fit. `plan`: along the flight plan the UAV declared at the episode's start
    (`marl_uav.sim.observe.declare_plan`; `train.team.heading=planned` declares its plan), the
    duty where none was declared. Causal too: an open-loop plan is known before it is flown.
    Needs `outlook`."""

    @property
    def per_gd_columns(self) -> int:
        """Columns of o[n] per GD: t_k, then (rate, Δx, Δy) with `extra_features`, then (capacity
        share, fitting ratio) with `outlook`."""
        return 1 + 3 * self.extra_features + 2 * self.outlook

    def __post_init__(self) -> None:
        if self.outlook_of != "duty" and not self.outlook:
            raise ConfigError(
                f"observation.outlook_of: {self.outlook_of} shapes the outlook columns; set observation.outlook=true"
            )


@dataclass(frozen=True, kw_only=True)
class ScenarioConfig:
    """The whole scenario. Defaults are the paper's §V-A setting."""

    seed: int = 3
    """Scenario seed: GD placement and the IID partition (not the episode seed). **(ours)** 3:
    with D = 40 Mbit its placement gives the paper's regime along the reference path — ω = 0.55
    infeasible for 52% of (GD, period) pairs, ω = 0.4 for 21%, ω = 0.2 for none — while seed 0
    happens to put every GD within ω = 0.4 range of the circle (`marl-uav scenario` prints the
    table for any seed)."""
    area: AreaConfig = field(default_factory=AreaConfig)
    gds: GDConfig = field(default_factory=GDConfig)
    flight: FlightConfig = field(default_factory=FlightConfig)
    path: PathConfig = field(default_factory=PathConfig)
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    offload: OffloadConfig = field(default_factory=OffloadConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    data: DataConfig = field(default_factory=DataConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)

    def __post_init__(self) -> None:
        check_finite(self)
        if self.seed < 0:
            raise ConfigError(f"seed: the scenario seed must be >= 0, got {self.seed}")
        k, u = self.gds.count, self.offload.max_offload
        if u > k:
            raise ConfigError(f"offload.max_offload: U = {u} exceeds gds.count K = {k}")
        n, ns = self.flight.num_slots, self.timing.n_sync
        if n < ns:
            raise ConfigError(f"flight.num_slots: N = {n} does not cover one sync period (timing.n_sync = {ns})")
        if self.gds.positions is not None:
            for p in self.gds.positions:
                if not self.area.contains(p):
                    raise ConfigError(f"gds.positions: {p} lies outside the area")
        a = self.area
        for name, p in (("start", self.flight.start), ("end", self.flight.end)):
            if not a.contains(p):
                raise ConfigError(
                    f"flight.{name}: {tuple(p)} lies outside the area x=[{a.x_min}, {a.x_max}] y=[{a.y_min}, {a.y_max}]"
                )
        # The start must be able to reach the end in the mission (return rule would fail).
        sx, sy = self.flight.start
        ex, ey = self.flight.end
        if math.hypot(ex - sx, ey - sy) > self.flight.step_m * (n - 1) + 1e-9:
            raise ConfigError("flight.end: unreachable from flight.start within the mission")

    @property
    def num_gds(self) -> int:
        return self.gds.count

    @property
    def num_periods(self) -> int:
        """|M| = ⌊(N-1)/N_sync⌋ + 1 (the last period may be cut short by the mission end)."""
        return (self.flight.num_slots - 1) // self.timing.n_sync + 1

    @property
    def num_ratios(self) -> int:
        """|Ω|, including 0."""
        return len(self.offload.ratios)


SCENARIO_SECTION = "scenario"
"""The run config's section that holds the scenario: the full spelling of a scenario key,
`scenario.gds.count`, is the one every command and `marl_uav.env(overrides=…)` take."""


def _short_scenario_key(text: str) -> bool:
    """`text` (`key=value`) names a scenario key without its section (`gds.count=8`)."""
    head = text.split("=", 1)[0].strip().split(".", 1)[0]
    return "=" in text and head in {f.name for f in fields(ScenarioConfig)}


def short_key_note(text: str) -> str:
    """The one-line note for a short scenario key: its full spelling."""
    return f"--set {text.strip()}: the full spelling is {SCENARIO_SECTION}.{text.strip()} (the short form still works)"


def scenario_keys(overrides: Sequence[str], note: Callable[[str], None] | None = None) -> list[str]:
    """Scenario overrides as the scenario file spells its keys (`gds.count=8`): the full
    spelling `scenario.gds.count=8` loses its section; the short one is kept, and `note` (if
    given) is told its full spelling (`short_key_note`)."""
    out = []
    for text in overrides:
        key = text.lstrip()
        if key.startswith(SCENARIO_SECTION + "."):
            out.append(key[len(SCENARIO_SECTION) + 1 :])
            continue
        if note is not None and _short_scenario_key(text):
            note(short_key_note(text))
        out.append(text)
    return out


def run_keys(overrides: Sequence[str], note: Callable[[str], None] | None = None) -> list[str]:
    """Run-config overrides (`train.episodes=50`, `scenario.gds.count=8`) with a short scenario
    key (`gds.count=8`, what the scenario commands took) given its section; `note` (if given) is
    told each such full spelling."""
    out = []
    for text in overrides:
        if _short_scenario_key(text):
            if note is not None:
                note(short_key_note(text))
            out.append(f"{SCENARIO_SECTION}.{text.lstrip()}")
        else:
            out.append(text)
    return out


def load_scenario(path: str | Path | None = None, overrides: list[str] | None = None) -> ScenarioConfig:
    """Load a scenario YAML (values only) with `--set` overrides, spelt `scenario.gds.count=8`
    or (short) `gds.count=8` (`scenario_keys`); defaults = the paper. A run config (sections
    `scenario`, `train`, `eval`, `run`) is refused with a hint."""
    if path is not None:
        raw = read_yaml(path)
        if isinstance(raw, dict) and {"scenario", "train", "eval", "run"} & set(raw):
            raise ConfigError(
                f"{path}: this is a run config (sections {', '.join(sorted(map(str, raw)))}), not a scenario file; "
                "`marl-uav train` / `run` take it with --config, and its `scenario:` section is the scenario"
            )
    return load(ScenarioConfig, path, scenario_keys(overrides or []))


def scenario_from_dict(data: dict) -> ScenarioConfig:
    return from_dict(ScenarioConfig, data)
