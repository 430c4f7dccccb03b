"""Bad input is refused before a run or an export writes anything, and every refusal is one CLI line.

IceMaze (no images) and the synthetic env keep these fast; a full disk is simulated by an OSError(ENOSPC) from
the write that would hit it.
"""

from __future__ import annotations

import errno
import hashlib
import json
import re
import shutil
from pathlib import Path

import pytest
import torch
from test_store import make_dataset  # tests/ is on sys.path (rootdir conftest, no package)

from pipeline.actors.collect import CollectConfig, collect
from pipeline.algos.imitation import open_label_datasets
from pipeline.checkpoints import files as checkpoint_module
from pipeline.checkpoints.files import load_agent, save_checkpoint
from pipeline.checkpoints.folders import latest_checkpoint
from pipeline.cli import main
from pipeline.config import ConfigError, load_config
from pipeline.errors import NavpipeError
from pipeline.models import IceMazeAgent, ImageNavAgent
from pipeline.store import export as export_module
from pipeline.training.loop import Run, TrainConfig

ROOT = Path(__file__).resolve().parents[1]
ICEMAZE_MODEL = ROOT / "models" / "icemaze"
PROGRESS = re.compile(r"\d+%\||it/s\]|examples/s\]")  # lerobot's progress bars, also on stderr
ICE = {"max_steps": 8, "render_images": False}
ICE_BC = [
    "env=icemaze", "algo=bc", "eval_episodes=0", "iterations=1", "env_config.max_steps=8",
    "env_config.render_images=false", "model.hidden_size=32", "model.use_images=false",
    "model.action_head=bounded", "imitation.steps_per_iteration=1", "imitation.batch_episodes=2",
]  # fmt: skip


@pytest.fixture(scope="module")
def oracle_dataset(tmp_path_factory) -> Path:
    """4 IceMaze episodes of the env's oracle, 8 steps at most."""
    root = tmp_path_factory.mktemp("bad_input") / "oracle"
    cfg = CollectConfig(
        env="icemaze", policy="oracle", episodes=4, actors=1, in_process=True, out=str(root),
        episodes_per_shard=2, env_config=ICE, formats=("mcap",),
    )  # fmt: skip
    collect(cfg, show_progress=False)
    return root


@pytest.fixture(scope="module")
def synthetic_dataset(tmp_path_factory) -> Path:
    """4 episodes of the synthetic env (16 px views), both formats."""
    return make_dataset(tmp_path_factory.mktemp("bad_input") / "synthetic", episodes=4).root


def one_error_line(capsys, argv: list[str]) -> str:
    """Run the CLI; it must fail with exit 2 and exactly one ``navpipe <cmd>: error:`` line."""
    assert main(argv) == 2
    text = capsys.readouterr().err
    lines = [line for line in text.replace("\r", "\n").splitlines() if line.strip() and not PROGRESS.search(line)]
    assert len(lines) == 1 and lines[0].startswith(f"navpipe {argv[0]}: error: "), text
    return lines[0]


# ------------------------------------------------------------------ a run folder is untouched by bad input


def bc_config(*overrides: str) -> TrainConfig:
    return load_config(TrainConfig, overrides=[*ICE_BC, *overrides])


@pytest.mark.parametrize("which", ["wrong_env", "missing"])
def test_bad_imitation_dataset_leaves_no_run_and_the_rerun_trains(tmp_path, oracle_dataset, synthetic_dataset, which):
    bad = synthetic_dataset if which == "wrong_env" else tmp_path / "no_such_dataset"
    root = tmp_path / "run"
    with pytest.raises(NavpipeError):
        Run.create(root, bc_config(f"imitation.datasets=[{bad}]"))
    assert not root.exists()
    run = Run.create(root, bc_config(f"imitation.datasets=[{oracle_dataset}]"))
    assert latest_checkpoint(run.train(show_progress=False).parent.parent) is not None


def test_bad_validation_dataset_leaves_no_run(tmp_path, oracle_dataset, synthetic_dataset):
    root = tmp_path / "run"
    cfg = bc_config(f"imitation.datasets=[{oracle_dataset}]", f"imitation.validation_dataset={synthetic_dataset}")
    with pytest.raises(ConfigError, match="not"):
        Run.create(root, cfg)
    assert not root.exists()


def test_nan_init_from_leaves_no_run(tmp_path):
    agent = IceMazeAgent(hidden_size=32, use_images=False, action_head="bounded")
    with torch.no_grad():
        next(agent.parameters()).fill_(float("nan"))
    bad = save_checkpoint(tmp_path / "src", 0, agent)
    root = tmp_path / "run"
    cfg = load_config(TrainConfig, overrides=["env=icemaze", "env_config.render_images=false", f"init_from={bad}"])
    with pytest.raises(NavpipeError, match="non-finite"):
        Run.create(root, cfg)
    assert not root.exists()


def test_init_from_of_another_env_or_image_size_leaves_no_run(tmp_path):
    wide = save_checkpoint(tmp_path / "src", 0, ImageNavAgent(encoder="small_cnn", image_size=128, hidden_size=8))
    root = tmp_path / "run"
    for source, problem in ((ICEMAZE_MODEL, "IceMazeAgent"), (wide, "128 px")):
        with pytest.raises(NavpipeError, match=problem):
            Run.create(root, load_config(TrainConfig, overrides=[f"init_from={source}"]))
        assert not root.exists()


def test_unsupported_resolution_writes_no_config(tmp_path):
    root = tmp_path / "run"
    with pytest.raises(NavpipeError, match="image_size=32"):
        Run.create(root, load_config(TrainConfig, overrides=["env_config.resolution=32"]))
    assert not root.exists()


def test_labels_of_another_resolution_than_the_agent_are_refused(synthetic_dataset):
    gym_id = json.loads((synthetic_dataset / "manifest.json").read_text())["env_id"]
    with pytest.raises(ConfigError, match="16 px views, but the agent takes 64 px"):
        open_label_datasets((str(synthetic_dataset),), gym_id, 64)


# ------------------------------------------------------------------ one line, not a traceback


def test_long_run_or_out_paths_are_one_line(tmp_path, capsys):
    long = str(tmp_path / ("r" * 256))
    err = one_error_line(capsys, ["train", "--run", long, "env=icemaze"])
    assert "shorter path" in err
    err = one_error_line(capsys, ["eval", "--checkpoint", str(ICEMAZE_MODEL), "--episodes", "1", "--out", long])
    assert "shorter path" in err


@pytest.mark.parametrize("actors", ["0", "-3"])
def test_eval_refuses_a_count_of_actors_below_one(tmp_path, capsys, actors):
    argv = ["eval", "--checkpoint", str(ICEMAZE_MODEL), "--episodes", "1", "--actors", actors]
    err = one_error_line(capsys, [*argv, "--out", str(tmp_path / "eval")])
    assert "--actors" in err and not (tmp_path / "eval").exists()


def test_full_disk_while_writing_a_checkpoint_is_one_line(tmp_path, monkeypatch):
    agent = IceMazeAgent(hidden_size=8, use_images=False)
    first = save_checkpoint(tmp_path, 0, agent, trainer_state={"optimizer": {}})

    def full(path: Path, data: bytes) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(checkpoint_module, "_write_bytes_synced", full)
    with pytest.raises(NavpipeError, match=r"No space left.*free space.*--resume") as info:
        save_checkpoint(tmp_path, 1, agent, trainer_state={"optimizer": {}})
    assert "\n" not in str(info.value)
    assert latest_checkpoint(tmp_path) == first
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["ckpt_000000", "latest"]


def test_weights_that_do_not_fit_name_the_first_keys_in_one_line(tmp_path):
    ckpt = save_checkpoint(tmp_path, 0, IceMazeAgent(hidden_size=8, use_images=False))
    meta = json.loads((ckpt / "meta.json").read_text())
    meta["agent_kwargs"]["hidden_size"] = 16
    (ckpt / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(NavpipeError, match="other shapes of") as info:
        load_agent(ckpt)
    assert "\n" not in str(info.value)


def test_report_on_a_broken_config_is_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("iterations: [1, 2\nppo: {clip_coef: 0.2\n")
    (run / "logs.jsonl").write_text(json.dumps({"version": 1, "iteration": 0, "frames_total": 1}) + "\n")
    err = one_error_line(capsys, ["report", str(run), "--out", str(tmp_path / "report")])
    assert "config.yaml" in err and "not valid YAML" in err


# ------------------------------------------------------------------ export


def export_argv(dataset: Path, out: Path) -> list[str]:
    return ["export", str(dataset), "--to", "lerobot", str(out)]


def test_export_into_a_file_or_an_overlong_name_is_one_line(tmp_path, capsys, synthetic_dataset):
    (tmp_path / "FILE").write_text("x")
    assert "is a file" in one_error_line(capsys, export_argv(synthetic_dataset, tmp_path / "FILE" / "sub"))
    assert "shorter" in one_error_line(capsys, export_argv(synthetic_dataset, tmp_path / ("x" * 256)))


def test_export_with_a_long_but_valid_name_succeeds(tmp_path, capsys, synthetic_dataset):
    out = tmp_path / ("y" * 245)
    assert main(export_argv(synthetic_dataset, out)) == 0
    assert (out / "meta" / "info.json").is_file()
    assert [p.name for p in tmp_path.iterdir()] == [out.name]


@pytest.mark.parametrize("code, fix", [(errno.ENOSPC, "free space"), (errno.EACCES, "may write")])
def test_export_write_failures_are_one_line_and_leave_nothing(
    tmp_path, capsys, monkeypatch, synthetic_dataset, code, fix
):
    def fail(*args, **kwargs):
        raise OSError(code, "simulated", str(tmp_path / "out"))

    monkeypatch.setattr(export_module, "_merge_episode_meta", fail)
    assert fix in one_error_line(capsys, export_argv(synthetic_dataset, tmp_path / "out"))
    assert list(tmp_path.iterdir()) == []


def test_export_inside_a_dataset_is_refused(tmp_path, capsys, synthetic_dataset):
    copy = tmp_path / "ds"
    shutil.copytree(synthetic_dataset, copy)
    err = one_error_line(capsys, export_argv(copy, copy / "shards" / "x"))
    assert "inside the dataset" in err and not (copy / "shards" / "x").exists()


def test_export_reports_what_it_holds_when_a_collect_appends_meanwhile(tmp_path, capsys, monkeypatch):
    source = make_dataset(tmp_path / "ds", episodes=4, formats=("mcap",)).root
    real = export_module._merge_episode_meta

    def merge_then_collect(*args, **kwargs):
        real(*args, **kwargs)
        make_dataset(source, episodes=4, formats=("mcap",))

    monkeypatch.setattr(export_module, "_merge_episode_meta", merge_then_collect)
    assert main(export_argv(source, tmp_path / "out")) == 0
    assert "exported 4 episodes" in capsys.readouterr().out


# ------------------------------------------------------------------ weights checksum


def test_checkpoints_record_the_sha256_of_their_weights(tmp_path):
    ckpt = save_checkpoint(tmp_path, 0, IceMazeAgent(hidden_size=8, use_images=False))
    meta = json.loads((ckpt / "meta.json").read_text())
    assert meta["weights_sha256"] == hashlib.sha256((ckpt / "model.safetensors").read_bytes()).hexdigest()


@pytest.mark.parametrize("model", ["icemaze", "imagenav", "imagenav_dagger_v0"])
def test_flipped_bytes_in_a_copy_of_a_shipped_model_are_refused(tmp_path, model):
    copy = tmp_path / model
    shutil.copytree(ROOT / "models" / model, copy)
    assert "weights_sha256" in json.loads((copy / "meta.json").read_text())
    data = bytearray((copy / "model.safetensors").read_bytes())
    data[-100] ^= 0xFF  # inside the last tensor: the file still parses
    (copy / "model.safetensors").write_bytes(bytes(data))
    with pytest.raises(NavpipeError, match=r"model\.safetensors.*sha256") as info:
        load_agent(copy)
    assert "\n" not in str(info.value)


def test_a_checkpoint_without_a_recorded_sha256_is_refused_unless_accepted_knowingly(
    tmp_path, monkeypatch, capsys, unverifiable_weights
):
    from pipeline.checkpoints.files import ACCEPT_UNVERIFIED

    copy = unverifiable_weights  # garbled weights: nothing can tell without the checksum
    argv = ["eval", "--checkpoint", str(copy), "--episodes", "1", "--actors", "1", "--out", str(tmp_path / "e")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "weights_sha256" in err and f"{ACCEPT_UNVERIFIED}=1" in err
    assert not (tmp_path / "e").exists()
    monkeypatch.setenv(ACCEPT_UNVERIFIED, "1")
    load_agent(copy)
