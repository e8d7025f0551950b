"""The house's import graph, read from the source (ast over marl_uav/ and agents/), nothing run.

* No cycle among first-party modules, counting every import — module level, inside functions,
  and under `if TYPE_CHECKING:` (a type-only import is not run, but a circle it closes is a
  circle of the design all the same: no type-only import may hide one).
* No function-level first-party import except where a command-line module defers its work, the
  package's lazy public constructors, and the few pairs of `DEFERRED` (each with its reason:
  an optional heavy dependency a caller must not pay for). Anything else inside a function
  would be there to dodge a cycle: move it to the top, or move what is shared down a floor.
* The simulator stands on numpy alone: nothing `marl_uav.sim` imports, directly or through
  other first-party modules, is torch or `marl_uav.inference` (the logit table it reads is
  `marl_uav.logits`).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("marl_uav", "agents")

DEFERRED: dict[tuple[str, str], str] = {
    ("marl_uav.envs.episode", "marl_uav.envs.render"): "matplotlib: an env loads it only when it renders",
    ("marl_uav.inference.build", "marl_uav.inference.compression"): (
        "torch: `marl-uav table` computes a table's metrics with build.py and without torch"
    ),
}
"""(importer, imported) function-level first-party imports that are allowed, with why."""


def is_command_module(module: str) -> bool:
    """A command-line module (`marl_uav.cli`, `*.cli`, `*_cli`): a command imports what it runs
    when it runs, so `marl-uav --help` loads no torch. Nothing imports these but the CLI, so
    their deferred imports cannot close a cycle (checked below)."""
    last = module.rsplit(".", 1)[-1]
    return last == "cli" or last.endswith("_cli")


LAZY_PACKAGE = "marl_uav"
"""`marl_uav/__init__.py` defers the env constructors (`marl_uav.env()` …): importing the
package loads neither the envs nor torch."""


@dataclass(frozen=True)
class Edge:
    importer: str
    imported: str
    line: int
    in_function: bool
    type_only: bool = False
    """Under `if TYPE_CHECKING:` (never run)."""


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def first_party_files() -> dict[str, Path]:
    files = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            files[module_name(path)] = path
    return files


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def imports_of(module: str, path: Path, modules: set[str], *, type_only: bool = False) -> list[tuple[str, int, bool]]:
    """(imported module, line, inside a function) of every runtime import in `path` (with
    `type_only`: of every import under `if TYPE_CHECKING:` instead): first-party targets resolved
    to the deepest module that exists, third-party ones by their top name."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out: list[tuple[str, int, bool]] = []

    def resolve(name: str) -> str:
        while name and name not in modules and "." in name:
            name = name.rsplit(".", 1)[0]
        return name

    def visit(node: ast.AST, in_function: bool, guarded: bool = False) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.body:
                    visit_one(sub, in_function, True)
                for sub in child.orelse:
                    visit_one(sub, in_function, guarded)
                continue
            visit_one(child, in_function, guarded)

    def visit_one(child: ast.AST, in_function: bool, guarded: bool) -> None:
        inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        wanted = guarded == type_only
        if isinstance(child, ast.Import) and wanted:
            for a in child.names:
                target = resolve(a.name) if a.name.split(".")[0] in PACKAGES else a.name.split(".")[0]
                out.append((target, child.lineno, in_function))
        elif isinstance(child, ast.ImportFrom) and wanted:
            if child.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - (child.level - 1)]
                src = ".".join([*base, *([child.module] if child.module else [])])
            else:
                src = child.module or ""
            if src.split(".")[0] in PACKAGES:
                for a in child.names:  # `from pkg import submodule` imports the submodule
                    sub = f"{src}.{a.name}"
                    out.append((sub if sub in modules else resolve(src), child.lineno, in_function))
            else:
                out.append((src.split(".")[0], child.lineno, in_function))
        visit(child, inner, guarded)

    visit(tree, False)
    return out


def graph(*, with_type_only: bool = False) -> tuple[dict[str, Path], list[Edge]]:
    """The first-party files and their runtime imports (and, `with_type_only`, the imports under
    `if TYPE_CHECKING:` too, marked `type_only`)."""
    files = first_party_files()
    modules = set(files)
    edges = []
    for mod, path in files.items():
        for target, line, in_function in imports_of(mod, path, modules):
            edges.append(Edge(mod, target, line, in_function))
        if with_type_only:
            for target, line, in_function in imports_of(mod, path, modules, type_only=True):
                edges.append(Edge(mod, target, line, in_function, type_only=True))
    return files, edges


def cycles(nodes: set[str], edges: list[Edge]) -> list[list[str]]:
    """The strongly connected components of more than one module, or a module importing itself
    (Tarjan's algorithm, iterative)."""
    succ: dict[str, set[str]] = {n: set() for n in nodes}
    for e in edges:
        if e.imported in nodes:
            succ[e.importer].add(e.imported)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for root in sorted(nodes):
        if root in index:
            continue
        work = [(root, iter(sorted(succ[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(succ[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1 or v in succ[v]:
                    found.append(sorted(comp))
    return found


def test_graph_reader_sees_known_imports() -> None:
    """The reader itself: it finds module-level and function-level edges the code has."""
    files, edges = graph()
    assert {"marl_uav.sim.world", "marl_uav.logits.table", "marl_uav.training.trainer"} <= set(files)
    pairs = {(e.importer, e.imported, e.in_function) for e in edges}
    assert ("marl_uav.sim.world", "marl_uav.logits.table", False) in pairs
    assert ("marl_uav.runs.cli", "marl_uav.runs.plots", True) in pairs
    assert ("marl_uav.sim.world", "numpy", False) in pairs


def test_cycle_finder_finds_a_planted_cycle() -> None:
    e = [Edge("a", "b", 1, False), Edge("b", "c", 1, True), Edge("c", "a", 1, False), Edge("c", "d", 1, False)]
    assert cycles({"a", "b", "c", "d"}, e) == [["a", "b", "c"]]
    assert cycles({"a", "b"}, [Edge("a", "b", 1, False)]) == []


def test_graph_reader_sees_type_only_imports() -> None:
    """A type-only import is an edge of the design: the reader finds it (and keeps it apart)."""
    _, edges = graph(with_type_only=True)
    assert ("marl_uav.inference.build", "marl_uav.inference.model") in {
        (e.importer, e.imported) for e in edges if e.type_only
    }
    assert not any(e.type_only for e in graph()[1])


def test_no_cycle_among_first_party_modules() -> None:
    files, edges = graph(with_type_only=True)
    found = cycles(set(files), edges)
    assert not found, "import cycles (module level and function level together): " + "; ".join(
        " <-> ".join(c) for c in found
    )


def test_no_function_level_import_to_dodge_a_cycle() -> None:
    files, edges = graph()
    bad = [
        f"{files[e.importer].relative_to(ROOT)}:{e.line} imports {e.imported} inside a function"
        for e in edges
        if e.in_function
        and e.imported in files
        and not is_command_module(e.importer)
        and e.importer != LAZY_PACKAGE
        and (e.importer, e.imported) not in DEFERRED
    ]
    assert not bad, "move these imports to the top of their module (or what they share down a floor): " + "; ".join(bad)


def test_deferred_list_holds_only_live_pairs() -> None:
    """Every allowed pair is still a function-level import (a stale entry would hide a new one)."""
    _, edges = graph()
    live = {(e.importer, e.imported) for e in edges if e.in_function}
    assert set(DEFERRED) <= live, sorted(set(DEFERRED) - live)


def test_only_the_cli_imports_command_modules() -> None:
    """What lets the command modules defer their imports without hiding a cycle."""
    files, edges = graph()
    wrong = [
        f"{e.importer} -> {e.imported}"
        for e in edges
        if e.imported in files and is_command_module(e.imported) and not is_command_module(e.importer)
    ]
    assert not wrong, wrong


def test_the_sim_stands_on_numpy_alone() -> None:
    files, edges = graph()
    succ: dict[str, set[str]] = {}
    for e in edges:
        succ.setdefault(e.importer, set()).add(e.imported)
    start = [m for m in files if m == "marl_uav.sim" or m.startswith("marl_uav.sim.")]
    seen, todo, via = set(start), list(start), {m: m for m in start}
    while todo:
        m = todo.pop()
        for t in succ.get(m, ()):
            if t in files and t not in seen:
                seen.add(t)
                via[t] = m
                todo.append(t)
    bad = sorted(
        f"{m} imports {t}"
        for m in seen
        for t in succ.get(m, ())
        if t == "torch" or t == "marl_uav.inference" or t.startswith("marl_uav.inference.")
    )
    assert not bad, "the sim (or a module it stands on) reaches torch or the CNN pipeline: " + "; ".join(bad)


LEARNER_ONLY = (
    "marl_uav.hdrl.context",
    "marl_uav.hdrl.paths",
    "marl_uav.hdrl.critics",
    "marl_uav.hdrl.factorised_critic",
    "marl_uav.hdrl.qvalues",
    "marl_uav.hdrl.relax",
    "marl_uav.hdrl.slots",
    "marl_uav.hdrl.learner",
)
"""What only the algorithm (`marl_uav.hdrl`) and the run around it (`marl_uav.training`) may
import: the steps, critics, targets, relaxations."""
LEARNING = ("marl_uav.hdrl.", "marl_uav.training.")


def test_nothing_outside_training_imports_critics_or_optimisers() -> None:
    """The acting package (`agents`) and everything else take a `Policy`: no module outside
    `marl_uav.hdrl` / `marl_uav.training` imports a critic module, and none outside
    `marl_uav.hdrl` builds an optimiser (the CNN pipeline, `marl_uav.inference`, trains its
    classifiers and is the one other trainer)."""
    files, edges = graph()
    wrong = [
        f"{e.importer} -> {e.imported}"
        for e in edges
        if e.imported in LEARNER_ONLY and not e.importer.startswith(LEARNING)
    ]
    assert not wrong, wrong
    optimisers = sorted(
        m
        for m, path in files.items()
        if not m.startswith(("marl_uav.hdrl.", "marl_uav.inference."))
        and ("torch.optim" in path.read_text() or "optim.Adam" in path.read_text())
    )
    assert not optimisers, optimisers
    assert set(LEARNER_ONLY) <= set(files)  # the names are live (a rename would empty the check)


def test_the_command_line_starts_without_torch() -> None:
    """`marl-uav --help` and the config / table / scenario commands' parsers import no torch (a
    start that waits for torch's import is seconds, not a fraction of one)."""
    import subprocess
    import sys

    code = (
        "import sys; import marl_uav.cli as c; c.build_parser(); "
        "from marl_uav.runs.cli import config_text; config_text('train.loop'); "
        "import marl_uav.evaluation.config, marl_uav.training.config; "
        "print(sorted(m for m in ('torch', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
