"""Drawing the scenario: a reusable matplotlib function and the envs' frame renderer.

`draw_scenario(ax, gd_xy, reference_xy, trajectory, ...)` draws the area, the GDs (coloured by
local entropy, ringed when they offload), the reference path, a flown trajectory and the current
offload links onto any matplotlib Axes; the paper's trajectory figure and `marl-uav scenario`
use it. `EpisodeRenderer` turns an env's current state into an RGB frame (matplotlib Agg, no
pyplot, so it never needs a display) and, for `render_mode="human"`, shows it in a pygame window
(headless it warns once and draws nothing). Imported only when something renders.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from marl_uav.palette import gd_label, method_colour
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World

Area = tuple[float, float, float, float]

Z_FLIGHT, Z_REFERENCE, Z_GD = 2, 3, 4
"""Drawing order: flights, then the reference path above them, then the GDs on top."""
REFERENCE_STYLE: dict[str, Any] = {"ls": "--", "lw": 1.1, "color": "k", "marker": ".", "ms": 3, "zorder": Z_REFERENCE}
GD_COLOUR = "gold"
"""The GDs' fill: outside matplotlib's default colour cycle, so no method's flight shares it."""


class RenderedEpisode(Protocol):
    """What `EpisodeRenderer` reads of an env's episode (`marl_uav.envs.episode.Episode` is one):
    the renderer stands below the envs and never imports them."""

    world: World
    seed: int | None

    @property
    def state_(self) -> BatchState: ...

    def obs(self) -> np.ndarray: ...


def draw_scenario(
    ax: Axes,
    gd_xy: np.ndarray,
    reference_xy: np.ndarray,
    trajectory: np.ndarray | Sequence[np.ndarray] | None = None,
    *,
    area: Area | None = None,
    entropy: np.ndarray | None = None,
    offloading: np.ndarray | None = None,
    uav_xy: np.ndarray | None = None,
    trajectory_labels: Sequence[str] | None = None,
    title: str | None = None,
    legend: bool = True,
) -> Axes:
    """Draw one scenario in metres.

    gd_xy (K, 2); reference_xy (N, 2); trajectory (T, 2) or a list of them (several methods on
    one figure, labelled by `trajectory_labels`); area (x_min, x_max, y_min, y_max); entropy (K,)
    in [0, 1] colours the GDs; offloading (K,) bool rings the offloading GDs and, with `uav_xy`,
    draws their links to the UAV."""
    gd = np.asarray(gd_xy, dtype=float).reshape(-1, 2)
    ref = np.asarray(reference_xy, dtype=float).reshape(-1, 2)
    trajs: list[np.ndarray] = []
    if trajectory is not None:
        raw = [trajectory] if isinstance(trajectory, np.ndarray) else list(trajectory)
        trajs = [np.asarray(t, dtype=float).reshape(-1, 2) for t in raw]
    if area is not None:
        x0, x1, y0, y1 = area
        ax.add_patch(_rect(x0, y0, x1 - x0, y1 - y0))
        # the UAV may leave the area: keep everything drawn in view
        pts = np.vstack(
            [
                gd,
                ref,
                *trajs,
                np.asarray(uav_xy, dtype=float).reshape(-1, 2) if uav_xy is not None else np.empty((0, 2)),
            ]
        )
        x0, x1 = min(x0, pts[:, 0].min()), max(x1, pts[:, 0].max())
        y0, y1 = min(y0, pts[:, 1].min()), max(y1, pts[:, 1].max())
        pad = 0.03 * max(x1 - x0, y1 - y0)
        ax.set_xlim(x0 - pad, x1 + pad)
        ax.set_ylim(y0 - pad, y1 + pad)
    labels = list(trajectory_labels) if trajectory_labels is not None else ["flown"] * len(trajs)
    for t, lab in zip(trajs, labels):
        colour = method_colour(lab)
        ax.plot(t[:, 0], t[:, 1], lw=1.8, marker="o", ms=2.5, alpha=0.85, color=colour, zorder=Z_FLIGHT, label=lab)
    # Above the flights, thin and black: the path a flight is measured against stays visible.
    ax.plot(ref[:, 0], ref[:, 1], **REFERENCE_STYLE, label="reference path")
    style: dict[str, Any] = {"s": 70, "marker": "s", "edgecolors": "k", "zorder": Z_GD, "label": "GDs"}
    if entropy is not None:
        ent = np.clip(np.asarray(entropy, dtype=float), 0.0, 1.0)
        sc = ax.scatter(gd[:, 0], gd[:, 1], c=ent, cmap="viridis", vmin=0.0, vmax=1.0, **style)
    else:
        sc = ax.scatter(gd[:, 0], gd[:, 1], color=GD_COLOUR, **style)
    if entropy is not None:
        ax.figure.colorbar(sc, ax=ax, fraction=0.04, pad=0.02, label="local entropy / log C")
    off = np.zeros(len(gd), dtype=bool) if offloading is None else np.asarray(offloading, dtype=bool)
    if off.any():
        ax.scatter(
            gd[off, 0], gd[off, 1], s=220, facecolors="none", edgecolors="tab:red", lw=1.5, zorder=4, label="offloading"
        )
    if uav_xy is not None:
        q = np.asarray(uav_xy, dtype=float).reshape(2)
        for j in np.flatnonzero(off):
            ax.plot([q[0], gd[j, 0]], [q[1], gd[j, 1]], color="tab:red", lw=1.0, alpha=0.8)
        ax.scatter([q[0]], [q[1]], marker="^", s=110, color="tab:blue", edgecolors="k", zorder=5, label="UAV")
    away = label_directions(gd, np.vstack([ref, *trajs]))
    for k, ((x, y), (dx, dy)) in enumerate(zip(gd, away)):
        ax.annotate(
            gd_label(k),
            (x, y),
            textcoords="offset points",
            xytext=(9 * dx, 9 * dy),
            ha="left" if dx > 0.3 else "right" if dx < -0.3 else "center",
            va="bottom" if dy > 0.3 else "top" if dy < -0.3 else "center",
            fontsize=7,
            zorder=Z_GD,
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title, fontsize=9)
    if legend:  # below the map: it never covers a GD or a flight
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=7, frameon=False)
    return ax


def label_directions(gd_xy: np.ndarray, path_xy: np.ndarray) -> np.ndarray:
    """(K, 2) unit directions to write each GD's label in: away from the nearest point of the
    drawn paths (the reference path and the flights), so no label sits on a flown path."""
    out = np.tile(np.array([[1.0, 1.0]]) / np.sqrt(2.0), (len(gd_xy), 1))
    if len(path_xy) == 0:
        return out
    for k, g in enumerate(gd_xy):
        diff = g - path_xy
        near = path_xy[int(np.argmin(np.hypot(diff[:, 0], diff[:, 1])))]
        d = g - near
        if np.hypot(*d) < 1e-9:  # on the path: away from the path's centre instead
            d = g - path_xy.mean(axis=0)
        if np.hypot(*d) > 1e-9:
            out[k] = d / np.hypot(*d)
    return out


def _rect(x: float, y: float, w: float, h: float) -> Any:
    return Rectangle((x, y), w, h, fill=False, lw=1.0, ls=":", edgecolor="k")


def figure_to_rgb(fig: Figure) -> np.ndarray:
    """(H, W, 3) uint8 pixels of a figure drawn on an Agg canvas."""
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


class EpisodeRenderer:
    """Frames of one env's episode: rgb arrays, or a pygame window for human mode."""

    def __init__(self, episode: RenderedEpisode, *, fps: int = 4, size_px: int = 480) -> None:
        self.ep = episode
        self.fps = fps
        dpi = 80
        self.fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
        FigureCanvasAgg(self.fig)
        self._screen: Any = None
        self._clock: Any = None
        self._human_ok = True

    def reset(self) -> None:
        pass

    def rgb_array(self) -> np.ndarray:
        ep, world = self.ep, self.ep.world
        st = ep.state_
        cfg = world.cfg
        n = min(st.slot, world.num_slots - 1)
        a = cfg.area
        ent = ep.obs()[3 : 3 + world.num_gds]
        self.fig.clear()
        ax = self.fig.add_subplot(1, 1, 1)
        draw_scenario(
            ax,
            world.gd_xy_K2,
            world.ref_xy_N2,
            st.traj_BN2[0, : n + 1],
            area=(a.x_min, a.x_max, a.y_min, a.y_max),
            entropy=ent if cfg.observation.observe_entropy else None,
            offloading=st.selected_BK[0] & (st.ratio_idx_BK[0] > 0),
            uav_xy=st.q_B2[0],
            title=f"slot {st.slot}/{world.num_slots}  seed {ep.seed}",
        )
        self.fig.tight_layout()
        return figure_to_rgb(self.fig)

    def show(self) -> None:
        frame = self.rgb_array()
        if not self._human_ok:
            return
        try:
            import pygame

            if self._screen is None:
                pygame.display.init()
                self._screen = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
                pygame.display.set_caption("marl_uav CoInference")
                self._clock = pygame.time.Clock()
            surf = pygame.surfarray.make_surface(np.transpose(frame, (1, 0, 2)))
            self._screen.blit(surf, (0, 0))
            pygame.event.pump()
            pygame.display.flip()
            self._clock.tick(self.fps)
        except Exception as exc:  # no display (headless CI): human mode degrades to a no-op
            self._human_ok = False
            warnings.warn(f"render_mode='human': no window available ({exc}); nothing is shown", stacklevel=2)

    def close(self) -> None:
        if self._screen is not None:
            import pygame

            pygame.display.quit()
            self._screen = None
