"""The notebooks in notebooks/: each runs end to end, and each is committed
with its outputs stripped.

The run executes every notebook with nbclient in a ``python3`` kernel (the
``ipykernel`` of this venv: jupyter_client starts a kernel whose spec says
``python`` with ``sys.executable``), with ``SINGULARITY_OSC_NOTEBOOK_TEST=1``
in its environment, so that the notebook shortens its simulations, and a
temporary folder as its working directory, so that its output files land
there. A setup cell put in front makes ``DrakeDeprecationWarning`` an error
and reports the kernel's interpreter, which must be this one.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import nbclient
import nbformat
import pytest

NOTEBOOKS_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOKS_DIR.glob("*.ipynb"))
CELL_TIMEOUT = 600  # [s] per cell; the shortened runs take a few seconds

_SETUP = """\
import json
import sys
import warnings

from pydrake.common.deprecation import DrakeDeprecationWarning

warnings.simplefilter("error", DrakeDeprecationWarning)
print(json.dumps({"executable": sys.executable, "prefix": sys.prefix}))
"""


def test_notebooks_found():
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOKS_DIR}"


@pytest.mark.notebook
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path: Path, tmp_path: Path):
    nb = nbformat.read(path, as_version=4)
    nb.cells.insert(0, nbformat.v4.new_code_cell(_SETUP))
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=CELL_TIMEOUT,
        resources={"metadata": {"path": str(tmp_path)}},  # the kernel's cwd
    )
    env = {
        **os.environ,
        "SINGULARITY_OSC_NOTEBOOK_TEST": "1",
        "MPLBACKEND": "module://matplotlib_inline.backend_inline",
    }
    try:
        client.execute(env=env)
    except nbclient.exceptions.CellExecutionError as e:
        pytest.fail(f"{path.name}: a cell failed:\n{e}")

    setup = [o for o in nb.cells[0].outputs if o.get("name") == "stdout"]
    kernel = json.loads("".join(o.text for o in setup))
    assert Path(kernel["prefix"]).resolve() == Path(sys.prefix).resolve(), kernel
    assert Path(kernel["executable"]).resolve() == Path(sys.executable).resolve()
    errors = [
        o
        for cell in nb.cells
        for o in cell.get("outputs", ())
        if o.output_type == "error"
    ]
    assert not errors, errors


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stripped(path: Path):
    """Committed notebooks have no outputs and no execution counts (strip them
    with ``jupyter nbconvert --clear-output --inplace`` before committing)."""
    nb = nbformat.read(path, as_version=nbformat.NO_CONVERT)
    assert nb.nbformat == 4
    nbformat.validate(nb)
    assert nb.metadata.get("kernelspec", {}).get("name") == "python3"
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        assert cell.outputs == [], f"{path.name}: cell {i} has outputs"
        assert cell.execution_count is None, (
            f"{path.name}: cell {i} has an execution count"
        )
