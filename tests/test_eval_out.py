"""``navpipe eval --out`` writes only into a folder of its own: one that holds another stage's output (a dataset, a
run folder, a checkpoint, a run's checkpoints, a LeRobot export, a shipped model) or lies inside a checkpoint is
refused before anything is played, in one line naming what it holds, and is left as it was."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_store import make_dataset  # tests/ is on sys.path (rootdir conftest, no package)

from pipeline.checkpoints.files import save_checkpoint
from pipeline.cli import main
from pipeline.models import IceMazeAgent

ROOT = Path(__file__).resolve().parents[1]
EVAL = ["eval", "--policy", "random", "--env", "synthetic", "--episodes", "1", "--actors", "1", "--quiet"]


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _refused(capsys, out: Path) -> str:
    """Eval into ``out`` must fail with one line and leave ``out`` (if it exists) byte for byte as it was."""
    before = _files(out) if out.exists() else None
    assert main([*EVAL, "--out", str(out)]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("navpipe eval: error: "), lines
    assert (_files(out) if out.exists() else None) == before
    return lines[0]


@pytest.fixture(scope="module")
def stores(tmp_path_factory) -> dict[str, Path]:
    """One folder of each kind eval must not write into."""
    root = tmp_path_factory.mktemp("kinds")
    dataset = make_dataset(root / "dataset", episodes=1, formats=("mcap",)).root
    assert main(["export", str(dataset), "--to", "lerobot", str(root / "export")]) == 0
    checkpoint = save_checkpoint(root / "run", 0, IceMazeAgent(hidden_size=8, use_images=False))
    (root / "run" / "config.yaml").write_text("env: icemaze\n")
    owned = root / "relpose_run"
    owned.mkdir()
    (owned / "owner.json").write_text(json.dumps({"stage": "relpose"}))
    older = root / "older_run"  # an older navpipe's run folder: its stage's lock, config and logs
    older.mkdir()
    for name in ("relpose-agent.lock", "config.yaml", "logs.jsonl"):
        (older / name).write_text("")
    logs_only = root / "logs_only"
    logs_only.mkdir()
    (logs_only / "logs.jsonl").write_text("")
    return {"dataset": Path(dataset), "export": root / "export", "checkpoint": checkpoint, "run": root / "run",
            "checkpoints": root / "run" / "checkpoints", "owned": owned, "older": older,
            "logs_only": logs_only}  # fmt: skip


@pytest.mark.parametrize(
    "kind, says",
    [
        ("dataset", "holds a dataset (manifest.json)"),
        ("export", "holds a LeRobot dataset (meta/info.json)"),
        ("checkpoint", "holds a checkpoint (meta.json, model.safetensors)"),
        ("checkpoints", "holds a run's checkpoints"),
        ("run", "holds a run folder"),
        ("logs_only", "holds a run folder"),
        ("owned", "holds a navpipe relpose run"),
        ("older", "holds a navpipe relpose-agent run"),
    ],
)
def test_an_out_that_holds_another_stages_output_is_refused_naming_it(stores, capsys, kind, says):
    err = _refused(capsys, stores[kind])
    assert says in err and str(stores[kind]) in err, err


@pytest.mark.parametrize("model", ["imagenav", "imagenav_relpose", "icemaze"])
def test_a_shipped_model_folder_or_a_folder_inside_it_is_refused(capsys, model):
    folder = ROOT / "models" / model
    assert "holds a checkpoint" in _refused(capsys, folder)
    assert f"lies inside the checkpoint {folder}" in _refused(capsys, folder / "eval")
    assert not (folder / "eval").exists()


def test_an_out_inside_a_run_checkpoint_is_refused_and_a_folder_of_its_own_is_played(stores, tmp_path, capsys):
    assert "lies inside the checkpoint" in _refused(capsys, stores["checkpoint"] / "eval")
    out = tmp_path / "eval"
    assert main([*EVAL, "--out", str(out)]) == 0
    assert json.loads((out / "owner.json").read_text()) == {"stage": "eval"}
    assert (out / "results.json").is_file() and (out / "table.md").is_file()
    assert "already holds an evaluation" in _refused(capsys, out)
