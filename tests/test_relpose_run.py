"""``navpipe relpose`` keeps the run folder's promises: inputs checked before anything is written, one writer per
folder, a checkpoint and its log line committed together, and an exact ``--resume``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from safetensors.torch import load_file

from pipeline.actors.collect import CollectConfig, collect
from pipeline.cli import main
from pipeline.training import relpose as train_module
from pipeline.training.relpose import RelPoseConfig, train_relpose

TINY = {"resolution": 16, "difficulty": "easy", "max_steps": 12, "layout": {"min_rooms": 1, "max_rooms": 1}}


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> dict[str, str]:
    """Oracle episodes at 16 px in training and test scenes (and one dataset at 24 px for the size check)."""
    root = tmp_path_factory.mktemp("relpose_data")
    out = {}
    for name, split, seed, env in [("train", "train", 0, TINY), ("test", "test", 1, TINY),
                                   ("big", "train", 0, {**TINY, "resolution": 24})]:  # fmt: skip
        cfg = CollectConfig(env="imagenav", policy="oracle", episodes=4, actors=1, in_process=True, seed=seed,
                            out=str(root / name), formats=("mcap",), env_config=env, split=split)  # fmt: skip
        collect(cfg, show_progress=False)
        out[name] = str(root / name)
    return out


def _cfg(frames: dict[str, str], **fields) -> RelPoseConfig:
    base = dict(datasets=(frames["train"],), eval_dataset=frames["test"], resolution=16, dim=8, width=8, hidden=8,
                distance_bins=8, scenes_per_batch=2, frames_per_scene=4, eval_pairs=30, eval_band=(0.0, 4.0),
                minutes=0, max_steps=6, eval_every=2, threads=1, env_config=TINY)  # fmt: skip
    return RelPoseConfig(**{**base, **fields})


def _overrides(frames: dict[str, str], *extra: str) -> list[str]:
    return [f"datasets=[{frames['train']}]", f"eval_dataset={frames['test']}", "resolution=16", "dim=8", "width=8",
            "hidden=8", "distance_bins=8", "scenes_per_batch=2", "frames_per_scene=4", "eval_pairs=30",
            "eval_band=[0.0, 4.0]", "minutes=0", "max_steps=6", "eval_every=2", "threads=1",
            "env_config={resolution: 16, difficulty: easy, max_steps: 12, layout: {min_rooms: 1, max_rooms: 1}}",
            *extra]  # fmt: skip


def _weights(run: Path) -> dict[str, bytes]:
    return {p.name: (p / "model.safetensors").read_bytes() for p in sorted((run / "checkpoints").glob("ckpt_*"))}


def _lines(run: Path) -> list[dict]:
    timing = ("wall_s", "pairs_per_s")
    return [
        {k: v for k, v in json.loads(x).items() if k not in timing}
        for x in (run / "logs.jsonl").read_text().splitlines()
    ]


def test_a_relpose_run_killed_and_resumed_gives_the_unkilled_runs_checkpoints_bit_for_bit(
    frames, tmp_path, monkeypatch
):
    unkilled = tmp_path / "unkilled"
    train_relpose(_cfg(frames), unkilled, show_progress=False)
    assert sorted(_weights(unkilled)) == ["ckpt_000000", "ckpt_000002", "ckpt_000004", "ckpt_000006"]

    # Kill after checkpoint 4 is written but before its log line: the resume must write that line, then go on.
    killed = tmp_path / "killed"
    real = train_module.append_log

    def die_at_step_4(root, record, writer=None, **kwargs):
        if record["step"] == 4:
            raise KeyboardInterrupt
        real(root, record, writer, **kwargs)

    monkeypatch.setattr(train_module, "append_log", die_at_step_4)
    with pytest.raises(KeyboardInterrupt):
        train_relpose(_cfg(frames), killed, show_progress=False)
    monkeypatch.undo()
    assert [x["step"] for x in _lines(killed)] == [0, 2]
    assert main(["relpose", "--resume", str(killed), "--quiet"]) == 0
    assert _weights(killed) == _weights(unkilled)
    assert _lines(killed) == _lines(unkilled)
    state = load_file(killed / "checkpoints" / "ckpt_000006" / "model.safetensors")
    assert state, "the final checkpoint holds the network"


def test_resuming_a_finished_relpose_run_says_so_and_writes_nothing(frames, tmp_path, capsys):
    run = tmp_path / "done"
    train_relpose(_cfg(frames, max_steps=2), run, show_progress=False)
    before = sorted(str(p.relative_to(run)) for p in run.rglob("*"))
    assert main(["relpose", "--resume", str(run)]) == 0
    assert "is complete" in capsys.readouterr().out
    assert sorted(str(p.relative_to(run)) for p in run.rglob("*")) == before


def test_a_checkpoint_leftover_of_a_killed_write_is_removed_and_the_log_matches_the_checkpoints(frames, tmp_path):
    run = tmp_path / "run"
    train_relpose(_cfg(frames, max_steps=2), run, show_progress=False)
    leftover = run / "checkpoints" / ".tmp-ckpt_000004-12345"
    leftover.mkdir()
    (run / "logs.jsonl").write_text((run / "logs.jsonl").read_text() + '{"step": 4, "cut sho')  # a torn line
    with open(run / "checkpoints" / "ckpt_000002" / "meta.json") as f:
        meta = json.load(f)
    meta["finished"] = False  # as if killed mid-run, so the resume goes on to the new max_steps
    (run / "checkpoints" / "ckpt_000002" / "meta.json").write_text(json.dumps(meta))
    cfg = (run / "config.yaml").read_text().replace("max_steps: 2", "max_steps: 4")
    (run / "config.yaml").write_text(cfg)
    assert main(["relpose", "--resume", str(run), "--quiet"]) == 0
    assert not leftover.exists()
    steps = [json.loads(x)["step"] for x in (run / "logs.jsonl").read_text().splitlines()]
    assert steps == [0, 2, 4] and sorted(p.name for p in (run / "checkpoints").glob("ckpt_*")) == [
        "ckpt_000000", "ckpt_000002", "ckpt_000004"]  # fmt: skip


def test_two_relpose_runs_into_one_folder_the_second_is_refused(frames, tmp_path):
    run = tmp_path / "run"
    argv = [sys.executable, "-m", "pipeline.cli", "relpose", "--run", str(run), "--quiet",
            *_overrides(frames, "max_steps=0", "minutes=0.5")]  # fmt: skip
    first = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (run / "logs.jsonl").exists():  # the first holds the lock and has logged step 0
            assert time.monotonic() < deadline and first.poll() is None, first.communicate()
            time.sleep(0.2)
        resume = [*argv[:4], "--resume", str(run), "--quiet"]
        second = subprocess.run(resume, capture_output=True, text=True, timeout=120)
        assert second.returncode == 2, second.stderr
        assert "another navpipe relpose" in second.stderr and f"pid {first.pid}" in second.stderr
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()


@pytest.mark.parametrize(
    "item",
    ["eval_pairs=0", "distance_bins=0", "threads=0", "local_shifts=-1", "dim=0", "max_distance=0", "hidden=0",
     "learning_rate=-1", "max_episodes=-1", "image_size=24", "env_config.bogus=1", "resolution=32"],
)  # fmt: skip
def test_bad_relpose_input_is_one_line_exit_2_and_writes_nothing(frames, tmp_path, capsys, item):
    run = tmp_path / "run"
    assert main(["relpose", "--run", str(run), "--quiet", *_overrides(frames, item)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not run.exists()


def test_package_refuses_an_existing_target_and_one_inside_a_dataset(frames, tmp_path, capsys):
    run = tmp_path / "run"
    train_relpose(_cfg(frames, max_steps=0, minutes=0.001), run, show_progress=False)
    other = tmp_path / "other" / "checkpoints" / "ckpt_000003"
    other.mkdir(parents=True)
    (other / "meta.json").write_text("{}")
    for target, says in [(other, "already exists"), (Path(frames["train"]) / "model", "inside the dataset")]:
        assert main(["relpose", "--package", str(run), "--out", str(target)]) == 2
        assert says in capsys.readouterr().err
    assert (other / "meta.json").read_text() == "{}"
    assert main(["relpose", "--package", str(run), "--out", str(tmp_path / "packaged")]) == 0
    assert os.path.isfile(tmp_path / "packaged" / "model.safetensors")
