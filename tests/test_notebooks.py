"""Every notebook in notebooks/ runs top to bottom on the tiny run that tests/test_report.py builds, and every
committed notebook is clean (no outputs that the code might no longer produce).

The notebooks read their data from NAVPIPE_DATA (a dataset: the run's own, stored as LeRobot and MCAP),
NAVPIPE_RUNS (run folders), NAVPIPE_PROBES (a probe --out folder) and NAVPIPE_ICEMAZE_RUN (the tiny IceMaze run;
04 plays the scripted policies as well). About a minute and a half for the four, after the shared data is built.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from test_report import tiny_data, tiny_icemaze_run

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    names = [p.stem for p in NOTEBOOKS]
    assert names == ["01_explore_dataset", "02_compare_runs", "03_probes", "04_icemaze"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebook_has_no_outputs(path):
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    for cell in notebook.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name} carries outputs; clear them"


@pytest.fixture(scope="module")
def notebook_env(tmp_path_factory, monkeypatch_module):
    run = tiny_data(tmp_path_factory)
    monkeypatch_module.setenv("NAVPIPE_DATA", str(run / "dataset"))
    monkeypatch_module.setenv("NAVPIPE_RUNS", str(run))
    monkeypatch_module.setenv("NAVPIPE_PROBES", str(run / "probe"))
    monkeypatch_module.setenv("NAVPIPE_ICEMAZE_RUN", str(tiny_icemaze_run(tmp_path_factory)))
    monkeypatch_module.setenv("MUJOCO_GL", "egl")
    return run


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_top_to_bottom(path, notebook_env):
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(notebook, timeout=300, kernel_name="python3", resources={"metadata": {"path": path.parent}})
    client.execute()  # raises CellExecutionError, with the cell and its traceback, on the first failing cell
    code = [c for c in notebook.cells if c.cell_type == "code"]
    assert all(c.execution_count for c in code), "every code cell ran"
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors
    images = [o for c in code for o in c.outputs if "image/png" in o.get("data", {})]
    assert images, f"{path.name} drew no figure"
    text = "".join(o.get("text", "") for c in code for o in c.outputs)
    if path.stem == "04_icemaze":
        assert "equal the ones recomputed from the stored fields: True" in text
    if path.stem == "01_explore_dataset":
        assert "LeRobot and MCAP agree on images and actions in" in text
        agreed = text.split("agree on images and actions in ")[1].split(" episodes")[0]
        assert agreed.split("/")[0] == agreed.split("/")[1] != "0"
