"""Shared test set-up: offscreen EGL rendering, and small ImageNav configs so the suite stays fast on 2 cores."""

import json
import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


@pytest.fixture
def unverifiable_weights(tmp_path) -> Path:
    """A copy of models/icemaze whose meta records no weights checksum and whose weights are garbled: nothing
    can tell the damage, so loading it needs NAVPIPE_ACCEPT_UNVERIFIED_WEIGHTS=1."""
    copy = tmp_path / "icemaze"
    shutil.copytree(Path(__file__).resolve().parents[1] / "models" / "icemaze", copy)
    meta = json.loads((copy / "meta.json").read_text())
    meta.pop("weights_sha256")
    (copy / "meta.json").write_text(json.dumps(meta))
    data = bytearray((copy / "model.safetensors").read_bytes())
    data[-100] ^= 0xFF
    (copy / "model.safetensors").write_bytes(bytes(data))
    return copy
