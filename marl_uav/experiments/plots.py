"""Figures from a sweep's `results.json`: accuracy vs a grid axis (Fig. 3) and per-GD offloading
success bars (Table IV). Reads only the results file; matplotlib with the Agg backend."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from marl_uav.envs.render import gd_label
from marl_uav.schema import ConfigError, read_json
from marl_uav.training.plots import plot_training_curve


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def load_results(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    if path.name == "metrics.json" or (path.parent / "log.csv").is_file():
        raise ConfigError(
            f"{path}: this is a training run's file, not a sweep's results.json; "
            f"plot the run directory instead: marl-uav plot {path.parent}"
        )
    if not path.is_file():
        raise ConfigError(f"{path}: no sweep results file (run `marl-uav sweep` first)")
    data = read_json(path, "sweep results file")
    if "groups" not in data:
        raise ConfigError(f"{path}: not a sweep results file (no 'groups')")
    return data


def _rows(group: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {r["name"]: r for r in group["table"]["rows"]}


def accuracy_vs_axis(data: dict[str, Any], out: Path, axis: str | None = None) -> Path | None:
    """Accuracy (mean ± std over seeds) of each method against grid axis `axis` (default: the
    first); the genie and local-only bounds dashed. None if the sweep has no grid."""
    keys = data.get("grid_keys") or []
    if not keys:
        return None
    axis = axis or keys[0]
    if axis not in keys:
        raise ConfigError(f"--axis: {axis!r} is not a grid key of this sweep ({keys})")
    plt = _pyplot()
    xs = [g["grid"][axis] for g in data["groups"]]
    series: dict[str, list[tuple[float, float | None, float | None]]] = {}
    for x, g in zip(xs, data["groups"]):
        for name, row in _rows(g).items():
            if name.startswith("genie_policy_path:") or (
                row["kind"] == "bound" and name not in ("genie", "local_only")
            ):
                continue
            c = row["cells"]["accuracy"]
            series.setdefault(name, []).append((float(x), c["mean"], c["std"]))
    fig, ax = plt.subplots(figsize=(7.5, 4))
    for name, pts in series.items():
        pts = [p for p in pts if p[1] is not None]
        if not pts:
            continue
        x, m, s = zip(*pts)
        style = {"linestyle": "--", "marker": None} if name in ("genie", "local_only") else {"marker": "o"}
        ax.errorbar(x, [100 * v for v in m], yerr=[100 * (v or 0.0) for v in s], label=name, capsize=3, **style)
    short = axis.rsplit(".", 1)[-1]
    ax.set_xlabel(short + (" (m)" if short.endswith("_m") else ""))
    ax.set_ylabel("classification accuracy (%)")
    ax.set_title(f"{data['experiment']}: accuracy vs {short}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    path = out / f"accuracy_vs_{short}.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def success_per_gd(data: dict[str, Any], out: Path, group: str | None = None) -> Path:
    """Bars of the per-GD successful-offloading ratio (mean over seeds) for each method, at grid
    point `group` (a label such as `d_max_m=800`; default: the one with d_max 800 if present,
    else the first)."""
    groups = {g["label"]: g for g in data["groups"]}
    if group is None:
        group = next((lbl for lbl in groups if "d_max_m=800" in lbl), next(iter(groups)))
    if group not in groups:
        raise ConfigError(f"--group: {group!r} is not a grid point of this sweep ({list(groups)})")
    plt = _pyplot()
    methods = [(n, r) for n, r in _rows(groups[group]).items() if r["kind"] == "method"]
    k = max((len(r["aggregate"].get("offload_success_ratio_per_gd", [])) for _, r in methods), default=0)
    fig, ax = plt.subplots(figsize=(max(7.5, 1.2 * k + 4.5), 4))
    width = 0.8 / max(len(methods), 1)
    for i, (name, row) in enumerate(methods):
        per = row["aggregate"].get("offload_success_ratio_per_gd", [])
        # A GD that never attempted has no ratio: no bar (NaN), not a misleading 0.
        means = [100 * c["mean"] if c["mean"] is not None else float("nan") for c in per]
        stds = [100 * (c["std"] or 0.0) for c in per]
        lo = [min(s, m) if m == m else 0.0 for s, m in zip(stds, means)]  # keep the bars inside [0, 100]
        hi = [min(s, 100 - m) if m == m else 0.0 for s, m in zip(stds, means)]
        ax.bar([j + i * width for j in range(len(per))], means, width, yerr=[lo, hi], capsize=2, label=name)
    ax.set_xticks([j + 0.4 - width / 2 for j in range(k)], [gd_label(j) for j in range(k)])
    ax.set_ylabel("successful offloading ratio (%)")
    ax.set_title(f"{data['experiment']} ({group}): per-GD offloading success (no bar: never attempted)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = out / f"success_per_gd_{group.replace('=', '').replace(',', '_')}.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run_logs(path: Path) -> dict[str, Path]:
    """The training logs a directory holds: a run's own `log.csv`, or (a `marl-uav run`
    directory) each method subdirectory's, by method name; empty for anything else."""
    if (path / "log.csv").is_file():
        return {path.name: path / "log.csv"}
    return {d.name: d / "log.csv" for d in sorted(path.iterdir()) if (d / "log.csv").is_file()} if path.is_dir() else {}


def plot(
    target: str | Path, out_dir: str | Path | None = None, *, axis: str | None = None, group: str | None = None
) -> list[Path]:
    """`marl-uav plot TARGET`: a training run or `marl-uav run` directory → its training curve(s)
    (`training_curve.png`, the methods overlaid); a sweep directory or results.json → every
    sweep figure (`plot_results`). PNGs go to `out_dir` (default: beside TARGET's files)."""
    path = Path(target)
    logs = run_logs(path)
    if not logs:
        return plot_results(path, out_dir, axis=axis, group=group)
    out = Path(out_dir) if out_dir is not None else path
    out.mkdir(parents=True, exist_ok=True)
    first = next(iter(logs.values()))
    return [plot_training_curve(first, out / "training_curve.png", title=path.name, logs=dict(logs))]


def plot_results(
    results: str | Path, out_dir: str | Path | None = None, *, axis: str | None = None, group: str | None = None
) -> list[Path]:
    """Every figure of a sweep; PNGs go to `out_dir` (default: the results file's folder)."""
    data = load_results(results)
    res_path = Path(results)
    out = Path(out_dir) if out_dir is not None else (res_path if res_path.is_dir() else res_path.parent)
    out.mkdir(parents=True, exist_ok=True)
    paths = [p for p in (accuracy_vs_axis(data, out, axis),) if p is not None]
    paths.append(success_per_gd(data, out, group))
    return paths
