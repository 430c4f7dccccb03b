"""bench/gpu/run.sh, the prepared GPU benchmark, run on the CPU at tiny sizes: every step writes its part of one
results folder. The render steps run in the default suite; the learner and training steps only with the slow
tests (they take minutes on 2 cores)."""

import json
import os
import subprocess
from pathlib import Path

import pytest

from pipeline.envs.warp_rendering import warp_available

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "bench" / "gpu" / "run.sh"


def _run(out: Path, skip: str, timeout: int) -> subprocess.CompletedProcess:
    env = {**os.environ, "TINY": "1", "DEVICE": "cpu", "SKIP": skip, "PY": str(ROOT / ".venv" / "bin" / "python")}
    return subprocess.run(["bash", str(SCRIPT), str(out)], env=env, capture_output=True, text=True, timeout=timeout)


def test_script_parses():
    assert subprocess.run(["bash", "-n", str(SCRIPT)], capture_output=True).returncode == 0


@pytest.mark.skipif(not warp_available(), reason="mujoco-warp / warp-lang not importable")
def test_render_steps_write_their_results(tmp_path):
    out = tmp_path / "results"
    proc = _run(out, skip="learner train", timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    warp = json.loads((out / "warp.json").read_text())
    assert {(r["case"], r["n"]) for r in warp["rows"]} == {("render", 4), ("render", 8), ("env", 4), ("env", 8)}
    assert all(r["rate"] > 0 for r in warp["rows"])
    gl = json.loads((out / "gl.json").read_text())
    assert {r["procs"] for r in gl["rows"]} == {1, 2}
    summary = (out / "summary.md").read_text()
    assert "## warp" in summary and "| render | warp | 8 | 1 |" in summary and "## failures\n\nnone" in summary


@pytest.mark.slow
@pytest.mark.skipif(not warp_available(), reason="mujoco-warp / warp-lang not importable")
def test_whole_script_at_tiny_sizes(tmp_path):
    out = tmp_path / "results"
    proc = _run(out, skip="", timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = (out / "summary.md").read_text()
    assert "| small_cnn | PPO+SSL |" in summary
    assert "end to end" in summary and (out / "train-run" / "checkpoints").is_dir()
