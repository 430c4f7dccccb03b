"""ImageNav's Warp renderer: its images, their agreement with GL (pixels and a GL-trained room-type probe), and
determinism. Runs on Warp's CPU backend; the same code renders on CUDA."""

import sys

import gymnasium as gym
import numpy as np
import pytest

import pipeline  # noqa: F401  (registers the envs)
from pipeline.config import ConfigError
from pipeline.envs import IMAGENAV_ID
from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.env import Scene, load_apartment
from pipeline.envs.render_agreement import AGREEMENT_LIMITS, image_agreement, random_poses, render_pairs
from pipeline.envs.warp_rendering import import_warp, warp_available

pytestmark = pytest.mark.skipif(
    not warp_available(), reason="mujoco-warp / warp-lang not importable: pip install -e '.[warp]'"
)

SMALL = {"resolution": 16}


def _scene(renderer: str, scene_id: int = 3, views: int = 4) -> Scene:
    cfg = ImageNavConfig(resolution=16, renderer=renderer)
    return Scene(scene_id, load_apartment(cfg.scene_seed, scene_id, cfg.layout), cfg, views=views)


def _poses(scene: Scene, n: int, seed: int = 0) -> np.ndarray:
    return random_poses(scene.navigable, scene.apartment.cell_size, n, np.random.default_rng(seed))


def test_warp_panoramas_have_the_env_layout_and_content():
    scene = _scene("warp")
    images = scene.render_poses(_poses(scene, 3), 1.25)
    assert images.shape == (3, 4, 16, 16, 3) and images.dtype == np.uint8
    assert images.std() > 10  # textured, lit rooms, not a blank frame
    assert not np.array_equal(images[0, 0], images[0, 2])  # the views look in different directions
    single = scene.render(*_poses(scene, 1)[0], 1.25)
    assert single.shape == (4, 16, 16, 3)


def test_warp_agrees_with_gl_and_the_metric_catches_divergence():
    gl, warp = render_pairs(SMALL, [0, 5, 40, 80], per_scene=4, seed=1)
    agreement = image_agreement(gl, warp)
    assert agreement.within(AGREEMENT_LIMITS), agreement
    # Controls: a wrong camera order or an upside-down image is far outside the limits.
    assert not image_agreement(gl, np.roll(warp, 1, axis=1)).within(AGREEMENT_LIMITS)
    assert not image_agreement(gl, warp[:, :, ::-1]).within(AGREEMENT_LIMITS)
    assert image_agreement(gl, gl).mismatch_fraction == 0.0


def test_agreement_metric_refuses_mismatched_inputs():
    a = np.zeros((2, 4, 8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match="shapes differ"):
        image_agreement(a, a[:1])
    with pytest.raises(ValueError, match="uint8"):
        image_agreement(a, a.astype(np.float32))


def test_same_poses_give_the_same_bytes_whatever_the_batch():
    first, second = _scene("warp"), _scene("warp")
    poses = _poses(first, 5, seed=2)
    batch = first.render_poses(poses, 1.25)
    np.testing.assert_array_equal(batch, second.render_poses(poses, 1.25))  # fresh renderer, same images
    np.testing.assert_array_equal(batch[3], second.render_poses(poses[3:4], 1.25)[0])  # alone or in a batch
    np.testing.assert_array_equal(batch[:2], first.render_poses(poses[:2], 1.25))  # smaller batch after larger


def test_torch_output_matches_numpy():
    import torch

    scene = _scene("warp", views=1)
    from pipeline.envs.warp_rendering import mocap_poses

    pos, quat = mocap_poses(_poses(scene, 2), 1.25)
    images = scene.batch_renderer.render(pos, quat)
    tensor = scene.batch_renderer.render_torch(pos, quat)
    assert tensor.dtype == torch.uint8 and tuple(tensor.shape) == (2, 1, 16, 16, 3)
    np.testing.assert_array_equal(tensor.numpy(), images)


def test_env_with_warp_plays_the_gl_episode_with_matching_images():
    """The renderer changes the pixels only: same seed, same episode, actions and info; images within limits."""
    envs = {r: gym.make(IMAGENAV_ID, config={**SMALL, "renderer": r}) for r in ("gl", "warp")}
    obs = {r: [] for r in envs}
    infos = {r: [] for r in envs}
    for r, env in envs.items():
        o, info = env.reset(seed=7)
        obs[r].append(o["rgb"])
        obs[r].append(o["goal"])
        for action in [1, 1, 2, 1, 3, 1, 1, 2, 1, 1]:
            o, _, _, _, info = env.step(action)
            obs[r].append(o["rgb"])
            infos[r].append((info["episode_id"], tuple(info["pose"]), info["oracle_action"], tuple(info["room_type"])))
        env.close()
    assert infos["gl"] == infos["warp"]
    assert image_agreement(np.stack(obs["gl"]), np.stack(obs["warp"])).within(AGREEMENT_LIMITS)


def test_same_seed_same_warp_episode_images():
    runs = []
    for _ in range(2):
        env = gym.make(IMAGENAV_ID, config={**SMALL, "renderer": "warp"})
        o, _ = env.reset(seed=11)
        frames = [o["goal"], o["rgb"]] + [env.step(a)[0]["rgb"] for a in [1, 2, 1, 3, 1]]
        runs.append(np.stack(frames))
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_renderer_config_errors_name_the_fix(monkeypatch):
    with pytest.raises(ConfigError, match="renderer='vulkan' is not one of"):
        ImageNavConfig(renderer="vulkan")
    monkeypatch.setitem(sys.modules, "mujoco_warp", None)  # as if the Warp extra were not installed
    with pytest.raises(ConfigError, match=r"pip install -e '\.\[warp\]'"):
        import_warp()


def test_gl_trained_probe_reads_warp_views_the_same():
    import torch

    from pipeline.models import build_encoder
    from probes.dataset import ProbeDataConfig
    from probes.linear import ProbeConfig
    from probes.render_agreement import probe_agreement

    data = ProbeDataConfig(train_images=240, val_images=120, num_train_scenes=6, num_test_scenes=3)
    torch.manual_seed(0)
    encoder = build_encoder("small_cnn", image_size=64)
    result = probe_agreement(data, ProbeConfig(epochs=6, patience=0, threads=1, batch_size=64), encoder)
    assert result.images == 120
    assert result.within_limits(), result
