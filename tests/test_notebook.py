"""analysis/results.ipynb executes headless (nbclient, the `analysis` extra) on a fresh clone: its
default input is the committed real sweep docs/results/dmax_check.json; papermill parameters
point it elsewhere. Any cell error fails the test."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
NOTEBOOK = ROOT / "analysis" / "results.ipynb"


def _outputs(nb) -> str:
    return "\n".join(
        o.get("text", "") if o.get("output_type") == "stream" else str(o.get("data", {}).get("text/plain", ""))
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
    )


def test_notebook_has_a_papermill_parameters_cell_and_no_outputs() -> None:
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1 and "RESULTS" in tagged[0].source
    assert "docs/results/dmax_check.json" in tagged[0].source
    assert (ROOT / "docs" / "results" / "dmax_check.json").is_file()
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")  # committed clean


@pytest.mark.parametrize("kernel_dir", ["analysis", "elsewhere"])
def test_notebook_executes_on_the_committed_sweep(
    kernel_dir: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """From analysis/ and with the kernel's working directory elsewhere (where it once said "no
    sweep results file" although the file was there): the default input is found."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    monkeypatch.delenv("MARL_UAV_RESULTS", raising=False)
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")  # CI exports Agg
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOK.parent if kernel_dir == "analysis" else tmp_path)}},
    )
    client.execute()  # raises CellExecutionError on any cell error
    text = _outputs(nb)
    assert "dmax_check" in text and "12 of 12 runs finished" in text
    assert any(
        o.get("output_type") == "display_data" and "image/png" in o.get("data", {})
        for c in nb.cells
        for o in c.get("outputs", [])
    )  # the figures were drawn


def test_notebook_takes_papermill_parameters(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pm = pytest.importorskip("papermill")
    nbformat = pytest.importorskip("nbformat")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    out = tmp_path / "out.ipynb"
    table = ROOT / "docs" / "results" / "default_table.json"  # another committed sweep, no grid axis
    pm.execute_notebook(
        str(NOTEBOOK),
        str(out),
        parameters={"RESULTS": str(table)},
        cwd=str(NOTEBOOK.parent),
        kernel_name="python3",
        progress_bar=False,
    )
    text = _outputs(nbformat.read(out, as_version=4))
    assert "default_table" in text and "this sweep has no grid axis" in text


SECTION_V = ROOT / "analysis" / "section_v.ipynb"


def test_section_v_notebook_redraws_every_committed_report(monkeypatch: pytest.MonkeyPatch) -> None:
    """analysis/section_v.ipynb runs headless on the committed docs/results reports and names
    each of them; where a Fig. 3 / Fig. 4 / Fig. 5 report exists a figure is drawn."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    from marl_uav.experiments.section_v import load_reports

    monkeypatch.delenv("MARL_UAV_REPORTS", raising=False)
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(SECTION_V, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")  # committed clean
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(SECTION_V.parent)}}
    )
    client.execute()
    text = _outputs(nb)
    reports = load_reports(ROOT / "docs" / "results")
    assert reports, "no committed §V report"
    for name, rep in reports.items():
        assert f"{name}: {rep['runs_finished']} of {rep['runs_planned']} runs" in text
    images = sum(
        o.get("output_type") == "display_data" and "image/png" in o.get("data", {})
        for c in nb.cells
        for o in c.get("outputs", [])
    )
    drawn = sum(n in reports for n in ("paper_fig3", "tradeoff_fig3")) > 0
    drawn += sum(n in reports for n in ("paper_noniid", "tradeoff_noniid", "paper_table5", "tradeoff_table5"))
    assert images >= drawn


def test_notebook_inputs_resolve_from_any_working_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The notebooks' default inputs (`docs/results/...`) and the former `../docs/results/...`
    open from the repository root, from analysis/ and from an unrelated directory alike."""
    import json

    from marl_uav.experiments.paths import REPO_ROOT, repo_path

    assert REPO_ROOT == ROOT.resolve()
    for cwd in (ROOT, ROOT / "analysis", tmp_path):
        monkeypatch.chdir(cwd)
        for given in ("docs/results/dmax_check.json", "../docs/results/dmax_check.json"):
            assert repo_path(given).resolve() == (ROOT / "docs" / "results" / "dmax_check.json").resolve(), (cwd, given)
        assert repo_path("docs/results").is_dir()
    (tmp_path / "docs" / "results").mkdir(parents=True)
    own = tmp_path / "docs" / "results" / "dmax_check.json"
    own.write_text("{}")
    monkeypatch.chdir(tmp_path)
    assert repo_path("docs/results/dmax_check.json") == Path("docs/results/dmax_check.json")  # the user's own first
    assert repo_path(tmp_path / "missing.json") == tmp_path / "missing.json"  # absolute: as given
    for name in ("results.ipynb", "section_v.ipynb"):  # the notebooks read through repo_path
        cells = json.loads((ROOT / "analysis" / name).read_text())["cells"]
        assert "repo_path(" in "".join("".join(c["source"]) for c in cells), name


def test_notebook_executes_from_the_repository_root_with_nbconvert(tmp_path: Path) -> None:
    """`jupyter nbconvert --execute` (the `analysis` extra) run from the repository root."""
    import os
    import shutil
    import subprocess
    import sys

    pytest.importorskip("nbconvert")
    pytest.importorskip("ipykernel")
    jupyter = shutil.which("jupyter", path=str(Path(sys.executable).parent))
    if jupyter is None:
        pytest.skip("no jupyter command beside this interpreter")
    out = tmp_path / "executed.ipynb"
    env = {k: v for k, v in os.environ.items() if k != "MARL_UAV_RESULTS"}
    env["MPLBACKEND"] = "Agg"
    p = subprocess.run(
        [jupyter, "nbconvert", "--to", "notebook", "--execute", str(NOTEBOOK), "--output", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    nbformat = pytest.importorskip("nbformat")
    text = _outputs(nbformat.read(out, as_version=4))
    assert "dmax_check" in text and "12 of 12 runs finished" in text
