"""The study notebooks execute and draw their figures from a results folder."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from tests.test_experiments import hand_made_results

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


def test_one_notebook_per_study():
    assert [p.stem for p in NOTEBOOKS] == [
        "fig2_lr_schedules_agents", "fig4_noise_fixed_mean", "fig4_noise_fixed_sigma", "fig5_auc_tasks",
    ]  # fmt: skip


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path, tmp_path, monkeypatch):
    hand_made_results(tmp_path)
    monkeypatch.setenv("STUDY_RESULTS", str(tmp_path))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(path, as_version=4)
    NotebookClient(
        notebook, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    ).execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs]
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the figure is drawn
    assert any("0.875" in str(o.get("data", {})) for o in outputs)  # the AUC table of the hand-made runs
    assert (tmp_path / "auc.csv").exists()
