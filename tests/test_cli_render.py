"""`navpipe --help`, `navpipe render` and its errors, run as a user runs them (a subprocess)."""

import subprocess
import sys

import pytest
from PIL import Image


def navpipe(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True, timeout=300)


def test_help_lists_the_commands():
    result = navpipe("--help")
    assert result.returncode == 0
    for command in ("render", "episodes", "demo"):
        assert command in result.stdout


def test_render_writes_maps_and_panoramas(tmp_path):
    out = tmp_path / "render"
    result = navpipe("render", "--episodes", "1", "--resolution", "16", "--difficulty", "easy", "--out", str(out))
    assert result.returncode == 0, result.stderr
    for name in ("episode_00_map.png", "episode_00_panoramas.png", "config.yaml", "episodes.json"):
        assert (out / name).is_file(), name
    width, height = Image.open(out / "episode_00_map.png").size
    assert width > 200 and height > 200


@pytest.mark.parametrize(
    "args, message",
    [
        (["resolution=0"], "resolution"),
        (["agent_radius=-1"], "agent_radius"),
        (["--episodes", "0"], "--episodes"),
    ],
)
def test_render_bad_input_is_one_clear_message(tmp_path, args, message):
    result = navpipe("render", "--out", str(tmp_path / "x"), *args)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr


def test_render_unwritable_output(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    result = navpipe("render", "--episodes", "1", "--out", str(blocker / "sub"))
    assert result.returncode == 2 and "writable" in result.stderr
