"""Where the analysis notebooks (`analysis/*.ipynb`) find their inputs from any working
directory: a relative path is read from the working directory when it is there, else from the
repository (the checkout this package is imported from), so `docs/results/dmax_check.json`
opens from the repository root, from `analysis/` and from anywhere else alike. Nothing here
reads a file.
"""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The checkout's root: `marl_uav/experiments/paths.py` → two folders up (an editable install,
which is how the notebooks and the tests run)."""


def repo_path(path: str | Path) -> Path:
    """`path` itself when it exists or is absolute; a relative one that the working directory
    lacks, from the repository root (`REPO_ROOT`); an old `../docs/...` (the notebooks' former
    default, relative to `analysis/`) from `analysis/`."""
    p = Path(path).expanduser()
    if p.is_absolute() or p.exists():
        return p
    for base in (REPO_ROOT, REPO_ROOT / "analysis"):
        if (base / p).exists():
            return (base / p).resolve()
    return p  # missing everywhere: the reader's own error names it as given
