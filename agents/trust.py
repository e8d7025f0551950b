"""Which import-path parts may be imported: a run directory, a sweep file or any config file is
data, and data never chooses code to run.

A team spec may name a part by import path (`train.team.router: my_pkg.routers:WindowRouter`,
`agents.team_spec`); importing it runs its module's top-level code. So an import path is
imported only if the user said so outside the file that names it — checked here, before any
import (`check_trusted`):

* the project's own parts (`agents` and its modules) always;
* a path an installed distribution declares in the `marl_uav.parts` entry-point group (its
  value, `pkg.mod:Class`; installing it was the opt-in);
* a path or module named in code: `with allowed_parts(["my_pkg"]): …`, `allow_parts([...])`
  (for the rest of the process), the `allow_parts=` argument of `single_agent_env` /
  `load_policy`, or a class handed to `train(cfg, out, parts=…)` (it is imported already);
* at the command line (`marl_uav.cli`): `--trust-parts my_pkg[,other.mod:Class]` anywhere on
  the line, and every import path typed in a `--set train.team.<group>=…` of that command.

An entry `pkg` trusts the module `pkg` and every module under it (`pkg.sub`); `pkg.mod:Class`
trusts that class only. Anything else is refused with one `ConfigError` line that says how to
opt in. This module imports nothing it checks.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from importlib import metadata
from typing import Any, TypeVar

from marl_uav.schema import ConfigError, parse_override

BUILTIN_PACKAGE = "agents"
"""The project's own parts: always trusted."""
ENTRY_POINT_GROUP = "marl_uav.parts"
"""The entry-point group whose values (`pkg.mod:Class`) are trusted parts."""

_allowed: frozenset[str] = frozenset()
"""The entries allowed now (module names or `pkg.mod:Class`); a plain global, so threads see it."""

T = TypeVar("T")


def _entries(paths: Iterable[str] | str) -> frozenset[str]:
    items = [paths] if isinstance(paths, str) else list(paths)
    out = set()
    for p in items:
        if not isinstance(p, str) or not p.strip(" ,"):
            raise ConfigError(f"trusted parts: expected module names or 'pkg.module:Class' strings, got {p!r}")
        out |= {e.strip() for e in p.split(",") if e.strip()}
    return frozenset(out)


def allowed() -> frozenset[str]:
    """The entries allowed now (for handing to a worker process: `call_allowing`)."""
    return _allowed


def allow_parts(paths: Iterable[str] | str) -> None:
    """Trust these modules (`pkg`, and everything under it) or classes (`pkg.mod:Class`) for the
    rest of the process — like `torch.serialization.add_safe_globals`."""
    global _allowed
    _allowed = _allowed | _entries(paths)


@contextmanager
def allowed_parts(paths: Iterable[str] | str | None) -> Iterator[None]:
    """Trust these modules or classes inside the block (None or empty: nothing more)."""
    global _allowed
    before = _allowed
    if paths:
        _allowed = _allowed | _entries(paths)
    try:
        yield
    finally:
        _allowed = before


def call_allowing(paths: frozenset[str], fn: Callable[..., T], *args: Any) -> T:
    """`fn(*args)` with `paths` trusted: a sweep's worker process gets the sweep's trust this way."""
    with allowed_parts(paths):
        return fn(*args)


def _installed() -> frozenset[str]:
    try:
        return frozenset(ep.value.strip() for ep in metadata.entry_points(group=ENTRY_POINT_GROUP))
    except Exception:  # noqa: BLE001 - broken metadata trusts nothing more
        return frozenset()


def is_trusted(path: str) -> bool:
    """Whether import path `pkg.mod:Class` may be imported now (see the module docstring)."""
    module = path.partition(":")[0]
    if module == BUILTIN_PACKAGE or module.startswith(BUILTIN_PACKAGE + "."):
        return True
    if path in _allowed:
        return True
    parts = module.split(".")
    if any(".".join(parts[:i]) in _allowed for i in range(1, len(parts) + 1)):
        return True
    return path in _installed()


def check_trusted(where: str, path: str) -> None:
    """`ConfigError` (one line, how to opt in) unless `path` may be imported; imports nothing."""
    if is_trusted(path):
        return
    module = path.partition(":")[0]
    raise ConfigError(
        f"{where}: {path!r} would import module {module!r}, which is not trusted: a config file or run directory "
        f"does not choose code to run; if you trust it, pass --trust-parts {module} (command line), use "
        f"allowed_parts([{module!r}]) (Python), or install it as a {ENTRY_POINT_GROUP!r} entry point"
    )


def typed_parts(overrides: Iterable[str]) -> frozenset[str]:
    """The import paths typed in `--set` overrides of a team's groups (`…team.router=pkg.mod:X`,
    `…team={router: pkg.mod:X}`): the command line that typed them trusts them."""
    groups = ("heading", "router", "experts")
    out: set[str] = set()
    for text in overrides:
        try:
            keys, value = parse_override(text)
        except ConfigError:
            continue  # the command itself reports a malformed override
        found: list[Any] = []
        if len(keys) >= 2 and keys[-2] == "team" and keys[-1] in groups:
            found.append(value)
        elif keys and keys[-1] == "team" and isinstance(value, dict):
            found += [value.get(g) for g in groups]
        out |= {v for v in found if isinstance(v, str) and ":" in v}
    return frozenset(out)
