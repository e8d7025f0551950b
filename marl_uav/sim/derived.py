"""Build-time checks of what the sim derives from a scenario: every value finite and in range.

Each config field is finite on its own (`ScenarioConfig.__post_init__`), but finite inputs can
still overflow together: 10 dBm·10³ is an OverflowError, −10⁴ dBm of noise a division by zero,
an altitude of 1e200 m squares to infinity, an exponent of 1000 makes every rate 0 and the
rate features 0/0. `check_derived(cfg, gd_xy_K2)` — run first thing by `World.build` — computes
the area's extent, the slant distances, the SNR at 1 m, the rate straight above a GD (r_max,
the rate features' normaliser), the rates at the nearest and farthest reachable points, a
window's capacity and the reward's deviation scale, and raises one `ConfigError` naming the
quantity, the inputs it came from and what was expected. It never changes a value.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from marl_uav.config import ScenarioConfig
from marl_uav.schema import ConfigError
from marl_uav.sim.channel import SHADOWING_MAX_Z, rate_from_distance
from marl_uav.sim.geometry import gd_positions

FLOAT32_MAX = float(np.finfo(np.float32).max)
"""Rewards and observations are float32 in the replay and the networks."""
CHANNEL_INPUTS = ("tx_power_dbm", "ref_gain_db", "noise_dbm", "bandwidth_hz")


def _inputs(cfg: ScenarioConfig, *names: str) -> str:
    """`section.field=value` of each dotted name, for the message."""
    out = []
    for name in names:
        section, key = name.split(".")
        out.append(f"{name}={getattr(getattr(cfg, section), key)!r}")
    return ", ".join(out)


def _value(fn: Callable[[], Any]) -> float:
    """fn() as a float; an overflow or a division by zero counts as infinite / NaN."""
    try:
        with np.errstate(all="ignore"):
            return float(fn())
    except (OverflowError, ZeroDivisionError, FloatingPointError):
        return math.inf


def _need(ok: bool, what: str, value: float, inputs: str, expected: str) -> None:
    if not ok:
        raise ConfigError(f"scenario: {what} is {value!r} ({inputs}); expected {expected}")


def _channel_inputs(cfg: ScenarioConfig) -> tuple[str, ...]:
    names = [f"channel.{n}" for n in CHANNEL_INPUTS]
    if cfg.channel.model == "log_distance":
        names += ["channel.path_loss_exponent", "channel.ref_distance_m"]
    names.append("channel.model")
    return tuple(names)


def check_derived(cfg: ScenarioConfig) -> None:
    """Raise ConfigError unless every build-time quantity of `cfg` is finite and in range."""
    ar, fl, ch = cfg.area, cfg.flight, cfg.channel
    area_in = _inputs(cfg, "area.x_min", "area.x_max", "area.y_min", "area.y_max")
    w, h_y = ar.x_max - ar.x_min, ar.y_max - ar.y_min
    diag = _value(lambda: math.hypot(w, h_y))
    _need(math.isfinite(diag), "the area's diagonal", diag, area_in, "a finite size (m)")
    h = fl.altitude_m
    reach = fl.step_m * (fl.num_slots - 1) / 2
    span = diag + 2 * math.sqrt(2) * reach  # bounds every UAV–GD and UAV–reference distance
    far_sq = _value(lambda: span * span + h * h)
    flight_in = _inputs(cfg, "flight.altitude_m", "flight.speed_mps", "flight.mission_s", "flight.num_slots")
    _need(math.isfinite(far_sq), "the largest squared slant distance (m²)", far_sq, f"{area_in}, {flight_in}", "finite")
    ch_in = _inputs(cfg, *_channel_inputs(cfg))
    snr1 = _value(lambda: ch.snr_at_1m)
    _need(math.isfinite(snr1) and snr1 > 0, "the SNR at 1 m (λp/σ²)", snr1, ch_in, "a finite number > 0")

    def rate(d: float) -> float:
        return _value(lambda: rate_from_distance(np.asarray(d), ch, h))

    r_max = rate(h or 1.0)
    _need(
        math.isfinite(r_max) and r_max > 0,
        "the rate straight above a GD, r_max (bit/s)",
        r_max,
        f"{ch_in}, flight.altitude_m={h!r}",
        "a finite rate > 0 (it normalises the rate features)",
    )
    # the observation spaces' bounds (`ObsLayout`), float32 in every view: the rate features' bound
    # with shadowing, the state's window capacity in payloads, the normalised positions
    sigma = ch.shadowing_db
    r_bound = (
        r_max
        if sigma == 0.0
        else _value(lambda: rate_from_distance(np.asarray(h or 1.0), ch, h, np.asarray(-SHADOWING_MAX_Z * sigma)))
    )
    shadow_in = f"{ch_in}, channel.shadowing_db={sigma!r}"
    ratio = _value(lambda: r_bound / r_max)
    _need(
        math.isfinite(r_bound) and ratio <= FLOAT32_MAX,
        "the rate bound at the most favourable shadowing draw over r_max (the rate features' upper bound)",
        ratio,
        shadow_in,
        f"a bound float32 can hold (<= {FLOAT32_MAX:.3g}): lower channel.shadowing_db",
    )
    payloads = _value(lambda: r_bound * fl.slot_s * (cfg.timing.n_sync - cfg.timing.n_local) / cfg.offload.payload_bits)
    _need(
        payloads <= FLOAT32_MAX,
        "a window's capacity in payloads at the rate bound (the state's capacity feature's bound)",
        payloads,
        f"{shadow_in}, offload.payload_bits={cfg.offload.payload_bits!r}, {flight_in}",
        f"a bound float32 can hold (<= {FLOAT32_MAX:.3g}): raise offload.payload_bits",
    )
    hx, hy = ar.half_extent
    mx, my = (fl.start[0] + fl.end[0]) / 2, (fl.start[1] + fl.end[1]) / 2
    cx, cy = ar.center
    pos = _value(lambda: max(abs(mx - cx) + reach + diag, abs(my - cy) + reach + diag) / min(hx, hy))
    _need(
        pos <= FLOAT32_MAX,
        "the largest normalised position feature ((reach + area size) / half the area's side)",
        pos,
        f"{area_in}, {flight_in}",
        f"a bound float32 can hold (<= {FLOAT32_MAX:.3g}): an area whose sides are not vanishingly small",
    )
    gd_xy_K2 = gd_positions(cfg)  # placed in a finite area (checked above)
    if len(gd_xy_K2):
        mx, my = (fl.start[0] + fl.end[0]) / 2, (fl.start[1] + fl.end[1]) / 2
        dx = np.maximum(np.abs(gd_xy_K2[:, 0] - mx) - reach, 0.0)
        dy = np.maximum(np.abs(gd_xy_K2[:, 1] - my) - reach, 0.0)
        near = float(np.sqrt(np.min(dx * dx + dy * dy) + h * h))  # the nearest the UAV may come
        r_near = rate(near)
        _need(
            math.isfinite(r_near) and near > 0,
            f"the rate at the nearest reachable slant distance ({near!r} m) to a GD",
            r_near,
            f"{ch_in}, flight.altitude_m={h!r}, gds.positions",
            "a finite rate: the UAV must not reach a GD's position at altitude 0",
        )
    r_far = rate(math.sqrt(far_sq))
    _need(math.isfinite(r_far) and r_far >= 0, "the rate at the farthest point (bit/s)", r_far, ch_in, "finite, >= 0")
    cap = _value(lambda: r_max * fl.slot_s * (cfg.timing.n_sync - cfg.timing.n_local))
    _need(math.isfinite(cap), "a window's capacity at r_max (bit)", cap, f"{ch_in}, {flight_in}", "finite")
    lam = cfg.reward.deviation_weight
    dev = _value(lambda: lam * (span / 1000.0) ** 2 * fl.num_slots)
    _need(
        dev <= FLOAT32_MAX,
        "the largest deviation penalty of an episode, λ·(max distance in km)²·N",
        dev,
        f"reward.deviation_weight={lam!r}, {area_in}, {flight_in}",
        f"a reward float32 can hold (<= {FLOAT32_MAX:.3g})",
    )
