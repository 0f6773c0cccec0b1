"""The notebooks in notebooks/: each runs end to end at SIZE=tiny and draws its main figure, and
each paired .ipynb has the same cells as its jupytext .py (the .py is the source of truth).

Every notebook runs in its own kernel (kernel name ``python3``: a registered spec, or else the
one ipykernel provides itself) in a temporary working directory, with
``SUITCASE_NOTEBOOK_SIZE=tiny``, its outputs directed there (``SUITCASE_NOTEBOOK_OUT``) and one
persistent JAX compilation cache shared by all of them, so that only the first notebook pays for
compiling the engine.  About 1–2 minutes in all on 2 CPU cores.

A slow-marked test (``-m slow``) runs every notebook the same way at its shipped default size
(``SUITCASE_NOTEBOOK_SIZE`` unset: ``full``), what a new user gets; about 3 minutes in all.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

jupytext = pytest.importorskip("jupytext")
nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
pytest.importorskip("xarray")

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("[0-9][0-9]_*.py"))
EXPECTED = [
    "01_fig3_time_histories",
    "02_fig4_basins",
    "03_fig9_boundary",
    "04_design_ef",
    "05_results_with_xarray",
    "06_design_charts",
    "07_edge_state",
]
CELL_TIMEOUT = 600  # s per cell; compilation alone can take ~40 s on 2 cores
FULL_CELL_TIMEOUT = 1800  # s per cell at the shipped size (a whole sweep is one cell)


def test_all_notebooks_present():
    assert [p.stem for p in NOTEBOOKS] == EXPECTED


@pytest.fixture(scope="session")
def jax_cache(tmp_path_factory):
    """One persistent JAX compilation cache for all the notebook kernels of the session."""
    return tmp_path_factory.mktemp("jax_compilation_cache")


def _kernel_env(cache: Path, size: str | None) -> dict[str, str]:
    """Environment of a notebook kernel: ``size`` (None: the notebook's own default), the
    shared compilation cache."""
    env = dict(os.environ)
    env.pop("SUITCASE_RESULTS", None)  # notebook 5 must make its own file
    env.pop("SUITCASE_NOTEBOOK_SIZE", None)
    if size is not None:
        env["SUITCASE_NOTEBOOK_SIZE"] = size
    env.update(
        {
            "JAX_COMPILATION_CACHE_DIR": str(cache),
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
            "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
            # the tests' conftest selects Agg; the kernels need the inline backend to show figures
            "MPLBACKEND": "module://matplotlib_inline.backend_inline",
            "PYTHONWARNINGS": "ignore::DeprecationWarning",
        }
    )
    return env


def _repo_files(where: Path) -> set[str]:
    return {
        str(p.relative_to(where))
        for p in where.rglob("*")
        if "__pycache__" not in p.parts and ".ipynb_checkpoints" not in p.parts
    }


def _run_notebook(path: Path, env: dict[str, str], where: Path, timeout: int | None) -> None:
    """Execute the notebook in a fresh kernel in ``where`` (its outputs go there too), keep the
    executed copy there (``NN_name.executed.ipynb``, also when a cell failed), and check that
    it ran without errors, displayed a figure, saved its main figure and wrote nothing into the
    repository's notebooks/."""
    nb = jupytext.read(path)
    before = _repo_files(NB_DIR)
    client = nbclient.NotebookClient(
        nb,
        timeout=timeout,
        kernel_name="python3",
        allow_errors=False,
        resources={"metadata": {"path": str(where)}},
    )
    try:
        # raises CellExecutionError (with the traceback) if a cell fails
        client.execute(env={**env, "SUITCASE_NOTEBOOK_OUT": str(where)})
    finally:
        nbformat.write(nb, where / f"{path.stem}.executed.ipynb")

    errors = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]
    assert not errors, errors
    images = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") in ("display_data", "execute_result")
        and "image/png" in o.get("data", {})
    ]
    assert images, f"{path.name} displayed no figure"
    main = where / f"{path.stem}_main.png"  # each notebook saves its main figure there
    assert main.is_file() and main.stat().st_size > 5000, f"{path.name}: no {main.name}"
    assert _repo_files(NB_DIR) == before, "a notebook wrote into the repository"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_tiny(path, jax_cache, tmp_path):
    _run_notebook(path, _kernel_env(jax_cache, "tiny"), tmp_path, CELL_TIMEOUT)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_at_shipped_size(path, jax_cache, tmp_path):
    """What a new user runs: SUITCASE_NOTEBOOK_SIZE unset, i.e. each notebook's default size
    (``full``, the shipped configs as they are). Minutes in all (notebooks/README.md has the
    measured times); the executed notebooks stay in pytest's temporary folders
    (``--basetemp=DIR`` to choose where)."""
    _run_notebook(path, _kernel_env(jax_cache, None), tmp_path, FULL_CELL_TIMEOUT)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_ipynb_in_sync_with_py(path):
    ipynb = path.with_suffix(".ipynb")
    assert ipynb.is_file(), f"{ipynb.name} missing: run `jupytext --to ipynb {path.name}`"
    from_py = jupytext.read(path)
    stored = nbformat.read(ipynb, as_version=4)

    def cells(nb):
        return [(c.cell_type, c.source.strip()) for c in nb.cells]

    assert cells(stored) == cells(from_py), (
        f"{ipynb.name} differs from {path.name}: edit the .py, then `jupytext --sync {path.name}`"
    )
    for c in stored.cells:
        if c.cell_type == "code":
            assert not c.outputs and c.execution_count is None, f"{ipynb.name} has outputs"
    assert stored.metadata.get("kernelspec", {}).get("name") == "python3"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_has_size_switch(path):
    text = path.read_text(encoding="utf-8")
    assert 'SIZE = os.environ.get("SUITCASE_NOTEBOOK_SIZE", "full")' in text


def test_example_measurements_are_marked_illustrative():
    from suitcase_jax.plot import read_measurements

    csv = NB_DIR / "data" / "fig9_measurements_example.csv"
    assert "ILLUSTRATIVE" in csv.read_text(encoding="utf-8")
    m = read_measurements(csv)
    assert m.K is not None and m.K > 0 and m.d0 is not None and m.v.size >= 5
