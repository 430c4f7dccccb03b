"""Probe sets rendered with MuJoCo Warp: the renderer field, stored configs and hashes of sets built
before it, the CLI override, and a tiny Warp set against the GL one of the same seed (same poses and labels,
images within the GL/Warp agreement limits, the same bytes twice). Two 32 px sets of 24 + 8 views; ~10 s."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_config, to_dict
from pipeline.envs.render_agreement import AGREEMENT_LIMITS, image_agreement
from pipeline.envs.warp_rendering import warp_available
from pipeline.store.manifest import compat_hash
from probes import ProbeDataConfig, ProbeJobConfig, build_probe_dataset, ensure_probe_dataset, load_probe_dataset
from probes.dataset import PROBE_ENV_ID, PROBE_META, SPLITS, render_split

TINY = dict(resolution=32, train_images=24, val_images=8, num_train_scenes=1, num_test_scenes=1, seed=3)
needs_warp = pytest.mark.skipif(not warp_available(), reason="mujoco-warp / warp-lang not importable")


def _without_renderer(cfg: ProbeDataConfig) -> dict:
    """The config as it was stored before the renderer field existed."""
    return {k: v for k, v in to_dict(cfg).items() if k != "renderer"}


@pytest.fixture(scope="module")
def gl_cfg(tmp_path_factory) -> ProbeDataConfig:
    cfg = ProbeDataConfig(name=str(tmp_path_factory.mktemp("probe") / "gl"), **TINY)
    build_probe_dataset(cfg, progress=False)
    return cfg


@pytest.fixture(scope="module")
def warp_cfg(tmp_path_factory) -> ProbeDataConfig:
    cfg = ProbeDataConfig(name=str(tmp_path_factory.mktemp("probe") / "warp"), renderer="warp", **TINY)
    build_probe_dataset(cfg, progress=False)
    return cfg


def test_default_renderer_leaves_stored_config_and_hash_as_before():
    cfg = ProbeDataConfig()
    assert to_dict(cfg)["renderer"] == "gl"
    stored = cfg.stored()
    assert "renderer" not in stored
    assert list(stored.items()) == list(_without_renderer(cfg).items())  # same keys, same order in probe.json
    assert compat_hash(PROBE_ENV_ID, stored) == compat_hash(PROBE_ENV_ID, _without_renderer(cfg))
    warp = ProbeDataConfig(renderer="warp").stored()
    assert warp["renderer"] == "warp" and compat_hash(PROBE_ENV_ID, warp) != compat_hash(PROBE_ENV_ID, stored)


def test_gl_set_on_disk_is_recorded_as_before_and_reused(gl_cfg):
    root = gl_cfg.path()
    manifest = json.loads((root / "manifest.json").read_text())
    old = _without_renderer(gl_cfg)
    assert manifest["env_config"] == old
    assert manifest["compat_hash"] == compat_hash(PROBE_ENV_ID, old)
    assert json.loads((root / PROBE_META).read_text())["config"] == old
    ensure_probe_dataset(gl_cfg, must_match=True, progress=False)  # a config without the key reads as gl
    with pytest.raises(ConfigError, match="renderer: stored 'gl', asked 'warp'"):
        ensure_probe_dataset(ProbeDataConfig(name=gl_cfg.name, renderer="warp", **TINY), must_match=True)


def test_renderer_choices_and_override(gl_cfg, tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"data.renderer='vulkan' is not one of \['gl', 'warp'\]"):
        ProbeDataConfig(renderer="vulkan")
    with pytest.raises(ConfigError, match=r"data.renderer='vulkan' is not one of \['gl', 'warp'\]"):
        load_config(ProbeJobConfig, None, ["data.renderer=vulkan"])
    assert load_config(ProbeJobConfig, None, ["data.renderer=warp"]).data.renderer == "warp"
    argv = ["probe", "--data", gl_cfg.name, "--out", str(tmp_path / "o"), "--random-init", "--no-progress"]
    assert main([*argv, "data.renderer=warp"]) == 2  # asking for warp on an existing GL set is refused
    assert "renderer: stored 'gl', asked 'warp'" in capsys.readouterr().err


@needs_warp
def test_warp_set_has_the_gl_poses_and_labels_and_agreeing_images(gl_cfg, warp_cfg):
    gl, warp = load_probe_dataset(gl_cfg.path()), load_probe_dataset(warp_cfg.path())
    assert warp.meta["config"]["renderer"] == "warp"
    for split in SPLITS:
        a, b = gl.split(split), warp.split(split)
        np.testing.assert_array_equal(a.labels, b.labels)
        np.testing.assert_array_equal(a.poses, b.poses)
        np.testing.assert_array_equal(a.scene_ids, b.scene_ids)
        assert b.images.shape == (len(a), 32, 32, 3) and b.images.std() > 10  # lit, textured rooms
        assert not np.array_equal(a.images, b.images)  # Warp rendered them, not GL
        agreement = image_agreement(a.images, b.images)
        assert agreement.within(AGREEMENT_LIMITS), (split, agreement)
    assert gl.meta["splits"] == warp.meta["splits"]  # class balance and scene ids too


@needs_warp
def test_same_seed_same_warp_images(warp_cfg):
    stored = load_probe_dataset(warp_cfg.path())
    for split in SPLITS:
        again = np.concatenate([p.images for p in render_split(warp_cfg, split, progress=False)])
        np.testing.assert_array_equal(again, stored.split(split).images)
