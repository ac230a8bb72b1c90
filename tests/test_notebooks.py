"""The notebooks run top to bottom on the CPU, through the public API only.

Each notebook executes in a fresh kernel (nbclient). The kernels share one JAX persistent
compilation cache for the test session, so a notebook that compiles the same episode as an
earlier one loads it (this keeps the suite's wall time down; every cell still runs). Set
``LGAS_NOTEBOOKS_WRITE=1`` to write the executed notebooks, with their outputs, back into
notebooks/ (to refresh what readers see on the web).
"""

import ast
import glob
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOKS = sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))
# minutes each on 2 cores with the arm in the loop: marked slow (the default run and CI run
# the quick start and the language notebook; `python -m pytest -m slow` runs these)
SLOW = {"02_data_and_training", "03_planner_and_baselines", "04_batched_throughput",
        "05_real_robot_loop"}
EXPECTED = {"00_quickstart", "01_language_and_roi", "02_data_and_training",
            "03_planner_and_baselines", "04_batched_throughput", "05_real_robot_loop"}


def _name(path):
    return os.path.splitext(os.path.basename(path))[0]


def _code(path):
    import nbformat

    nb = nbformat.read(path, as_version=4)
    return nb, [c.source for c in nb.cells if c.cell_type == "code"]


def test_the_notebooks_exist():
    assert EXPECTED <= {_name(p) for p in NOTEBOOKS}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_name)
def test_public_api_only(path):
    """`import lgas_jax as lg` and `lg.<name>` only, and every such name is exported."""
    import lgas_jax

    nb, cells = _code(path)
    used = set()
    for src in cells:
        tree = ast.parse(src)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("lgas_jax"):
                pytest.fail(f"{_name(path)}: 'from {node.module} import ...' -- use "
                            "`import lgas_jax as lg`")
            if isinstance(node, ast.Import):
                for a in node.names:
                    assert not a.name.startswith("lgas_jax.") and (
                        a.name != "lgas_jax" or a.asname == "lg"), f"{_name(path)}: {a.name}"
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id == "lg"):
                used.add(node.attr)
    missing = sorted(n for n in used if not hasattr(lgas_jax, n))
    assert not missing, (f"{_name(path)} uses lg.{', lg.'.join(missing)}, which lgas_jax/"
                         "__init__.py does not export")
    markdown = [c for c in nb.cells if c.cell_type == "markdown"]
    assert len(markdown) >= 3, "notebooks explain what they do"


@pytest.fixture(scope="session")
def compile_cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("jax_cache"))


@pytest.mark.parametrize("path", [pytest.param(p, id=_name(p), marks=[pytest.mark.slow]
                                               if _name(p) in SLOW else [])
                                  for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch, compile_cache):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", compile_cache)
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=900, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError with the failing cell and its traceback
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code"
                 for o in c.get("outputs", []))
    assert images >= 1, f"{_name(path)} shows no figure"
    if os.environ.get("LGAS_NOTEBOOKS_WRITE"):
        nbformat.write(nb, path)
