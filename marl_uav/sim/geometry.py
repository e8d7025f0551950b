"""Geometry of the scenario: reference path, GD placement, path deviation. Metres throughout."""

from __future__ import annotations

import numpy as np

from marl_uav.config import ScenarioConfig
from marl_uav.sim.rng import stream

_CIRCLE_SEGMENTS = 2048  # polyline resolution of the reference circle (arc error < 0.01 m)


def resample_polyline(points_P2: np.ndarray, n: int) -> np.ndarray:
    """`n` points at uniform arc length along the polyline (first and last points kept)."""
    pts = np.asarray(points_P2, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 1:
        raise ValueError(f"polyline must have shape (P, 2), got {pts.shape}")
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]
    if total == 0.0:
        return np.repeat(pts[:1], n, axis=0)
    s = np.linspace(0.0, total, n)
    x = np.interp(s, cum, pts[:, 0])
    y = np.interp(s, cum, pts[:, 1])
    out = np.stack([x, y], axis=1)
    out[0], out[-1] = pts[0], pts[-1]
    return out


def reference_polyline(cfg: ScenarioConfig) -> np.ndarray:
    """The reference route as a polyline: start → (circle loop | waypoints) → end."""
    start = np.asarray(cfg.flight.start, dtype=np.float64)
    end = np.asarray(cfg.flight.end, dtype=np.float64)
    p = cfg.path
    if p.kind == "circle":
        c = np.asarray(p.center, dtype=np.float64)
        d = start - c
        phi0 = np.arctan2(d[1], d[0]) if np.any(d != 0) else -np.pi / 2
        phi = phi0 + np.linspace(0.0, 2 * np.pi, _CIRCLE_SEGMENTS + 1)
        loop = c + p.radius_m * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        return np.vstack([start, loop, end])
    return np.vstack([start, np.asarray(p.waypoints, dtype=np.float64), end])


def reference_path(cfg: ScenarioConfig) -> np.ndarray:
    """q_ref[1..N] as (N, 2): the route resampled at uniform arc length."""
    return resample_polyline(reference_polyline(cfg), cfg.flight.num_slots)


def path_length(points_P2: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(points_P2), axis=0), axis=1)))


def gd_positions(cfg: ScenarioConfig) -> np.ndarray:
    """(K, 2) GD positions: explicit, or uniform in the area from the scenario seed."""
    if cfg.gds.positions is not None:
        return np.asarray(cfg.gds.positions, dtype=np.float64)
    rng = stream(cfg.seed, "placement")
    a = cfg.area
    x = rng.uniform(a.x_min, a.x_max, size=cfg.num_gds)
    y = rng.uniform(a.y_min, a.y_max, size=cfg.num_gds)
    return np.stack([x, y], axis=1)


def sq_norm2(d_X2: np.ndarray) -> np.ndarray:
    """x² + y² over the last axis (length 2). The same bits as `np.sum(d * d, -1)` and
    `einsum("bi,bi->b", d, d)` (two rounded products, one rounded sum, in that order), but a
    reduction over a length-2 axis pays per-row overhead (~60 ns a row at B = 1024); this is
    three elementwise operations."""
    x = d_X2[..., 0]
    y = d_X2[..., 1]
    return x * x + y * y


def deviation_sq(q_B2: np.ndarray, ref_2: np.ndarray) -> np.ndarray:
    """‖q − q_ref‖² per episode (m²)."""
    return sq_norm2(q_B2 - ref_2)


def path_deviation(traj_BN2: np.ndarray, ref_N2: np.ndarray) -> np.ndarray:
    """d_dev(Q) = sqrt(mean_n ‖q[n] − q_ref[n]‖²) per episode (m)."""
    d = np.asarray(traj_BN2) - np.asarray(ref_N2)[None]
    return np.sqrt(np.mean(np.sum(d * d, axis=-1), axis=-1))
