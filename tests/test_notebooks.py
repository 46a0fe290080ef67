"""The notebooks run top to bottom on tiny data (nbclient), parametrized by their environment
variables, and are stored with their outputs stripped."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from synthdata import write_dataset
from test_report import fake_sweep, train_config

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def execute(name: str, cwd: Path) -> nbformat.NotebookNode:
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}
    )
    client.execute()
    return nb


def outputs_text(nb: nbformat.NotebookNode) -> str:
    parts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            parts.append(out.get("text", ""))
            parts.extend(str(v) for k, v in out.get("data", {}).items() if k.startswith("text/"))
    return "\n".join(parts)


@pytest.fixture
def quiet_kernel(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # a few shared cores: one thread is faster
    monkeypatch.setenv("MKL_NUM_THREADS", "1")


@pytest.mark.parametrize("name", ["quickstart.ipynb", "analysis.ipynb"])
def test_notebook_is_stored_without_outputs(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code
    for cell in code:
        assert cell.outputs == [] and cell.execution_count is None


def test_quickstart_matches_two_shapes_of_a_tiny_checkpoint(tmp_path, monkeypatch, quiet_kernel):
    from rfmnet.cli.train import run_training

    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=4, split=(2, 2))
    write_dataset(root, "TINY_cloud", n_shapes=4, split=(2, 2), cloud=True, seed=4)
    cfg = train_config(
        "data=generic",
        f"data.root={root}",
        "data.name=TINY",
        "debug=tiny",
        "data.n_workers=1",
        "torch_threads=1",
    )
    result = run_training(cfg, tmp_path / "run")
    out = tmp_path / "figures"
    monkeypatch.setenv("RFMNET_CKPT", result["best_ckpt"])
    monkeypatch.setenv("RFMNET_NB_OUT", str(out))
    # the checkpoint alone configures the data; RFMNET_DATASET swaps the test set for its
    # point-cloud variant
    monkeypatch.setenv("RFMNET_DATASET", "TINY_cloud")
    text = outputs_text(execute("quickstart.ipynb", tmp_path))
    assert "trained on TINY" in text and "2 test pairs" in text
    assert "shape_002 -> shape_003: mean geodesic error" in text
    assert (out / "color_transfer.png").read_bytes()[:4] == b"\x89PNG"


def test_analysis_draws_the_table_and_curves_of_a_sweep(tmp_path, monkeypatch, quiet_kernel):
    sweep = fake_sweep(tmp_path, "ablation")
    out = tmp_path / "report"
    monkeypatch.setenv("RFMNET_SWEEP_DIR", str(sweep))
    monkeypatch.setenv("RFMNET_NB_OUT", str(out))
    nb = execute("analysis.ipynb", tmp_path)
    text = outputs_text(nb)
    assert "| Feat. Extr. | Comp. Fun. M. | Loss |" in text
    assert "| Yes | Yes | Yes | 6.10 ± 0.10 |" in text
    images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) >= 4  # loss, validation error, two PCK plots, the custom plot
    assert (out / "table.md").exists() and (out / "loss.png").exists()
