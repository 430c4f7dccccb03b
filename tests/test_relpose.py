"""Relative pose from two panoramas: pair labels, the strip's wrap-around, the network's equivariance, and the
all-pairs batch."""

import math

import numpy as np
import pytest
import torch

from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.env import ImageNavEnv, Scene, load_apartment
from pipeline.envs.imagenav.oracle import goal_in_agent_frame
from pipeline.models.relpose import STRIDE, RelPoseNet, circular_align, circular_xcorr
from pipeline.relpose.geometry import (
    angle_to_column,
    column_to_angle,
    relative_pose,
    shift_to_yaw,
    to_strip,
    yaw_to_shift,
)
from pipeline.relpose.loss import PairTargets, circular_peak, relpose_loss
from pipeline.relpose.pairs import FrameBank, band_pairs, pair_targets


def test_pair_labels_match_the_envs_goal_in_agent_frame():
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(0, 8, 200), rng.uniform(0, 8, 200), rng.uniform(-math.pi, math.pi, 200)])
    b = np.column_stack([rng.uniform(0, 8, 200), rng.uniform(0, 8, 200), rng.uniform(-math.pi, math.pi, 200)])
    bearing, distance, yaw = relative_pose(a, b)
    for k in range(200):
        d, brg = goal_in_agent_frame(tuple(a[k]), tuple(b[k]))
        assert distance[k] == pytest.approx(d) and math.cos(bearing[k] - brg) == pytest.approx(1.0)
    # Signs: B straight to the agent's left is +90 degrees; B facing 30 degrees more counter-clockwise is +30.
    left = relative_pose(np.array([1.0, 1.0, 0.0]), np.array([1.0, 2.0, math.radians(30)]))
    assert left[0] == pytest.approx(math.pi / 2) and left[1] == pytest.approx(1.0)
    assert left[2] == pytest.approx(math.radians(30))


def test_pair_labels_from_stored_poses_agree_with_the_envs_goal_labels():
    """The env's own per-step ``goal_bearing`` / ``goal_distance`` equal the labels from its pose and goal pose."""
    env = ImageNavEnv({"resolution": 16, "difficulty": "easy"})
    _, info = env.reset(seed=3)
    goal = np.asarray(info["goal_pose"])
    for action in [1, 2, 1, 1, 3, 1]:
        _, _, _, _, info = env.step(action)
        bearing, distance, _ = relative_pose(np.asarray(info["pose"]), goal)
        assert distance == pytest.approx(info["goal_distance"], abs=1e-5)
        assert math.cos(bearing - info["goal_bearing"]) == pytest.approx(1.0, abs=1e-6)
    env.close()


def test_columns_and_shifts_round_trip():
    n = 32
    angles = np.linspace(-math.pi, math.pi, 50, endpoint=False)
    np.testing.assert_allclose(np.cos(column_to_angle(angle_to_column(angles, n), n) - angles), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.cos(shift_to_yaw(yaw_to_shift(angles, n), n) - angles), 1.0, atol=1e-9)
    assert angle_to_column(math.pi / 4, n) == pytest.approx(n - 0.5)  # the strip's left edge: view 0's left edge
    assert angle_to_column(0.0, n) == pytest.approx(n / 8 - 0.5)  # straight ahead: the middle of view 0


def test_turning_the_agent_a_quarter_shifts_its_strip_one_view_to_the_right():
    cfg = ImageNavConfig(resolution=16)
    scene = Scene(5, load_apartment(cfg.scene_seed, 5, cfg.layout), cfg)
    rows, cols = np.nonzero(scene.navigable)
    x, y = scene.apartment.to_world(rows[len(rows) // 2], cols[len(cols) // 2])
    before = to_strip(scene.render(float(x), float(y), 0.4, cfg.eye_height))
    after = to_strip(scene.render(float(x), float(y), 0.4 + math.pi / 2, cfg.eye_height))
    scene.close()
    diff = np.abs(np.roll(before, 16, axis=1).astype(int) - after.astype(int))
    assert diff.mean() < 1.0  # the same pixels, up to rounding of the camera poses
    assert np.abs(before.astype(int) - after.astype(int)).mean() > 10  # and the scene is not uniform


@pytest.mark.parametrize("fusion", ["correlation"])
def test_correlation_fusion_is_equivariant_to_circular_shifts(fusion):
    torch.manual_seed(0)
    net = RelPoseNet(fusion, image_size=16, dim=16, width=8, hidden=16).eval()
    a = torch.randint(0, 256, (3, 16, 64, 3), dtype=torch.uint8)
    b = torch.randint(0, 256, (3, 16, 64, 3), dtype=torch.uint8)
    with torch.no_grad():
        base = net(a, b)
        for t in (1, 3):
            turned_b = net(a, torch.roll(b, t * STRIDE, dims=2))  # B turned counter-clockwise by t columns
            torch.testing.assert_close(turned_b.bearing, base.bearing, atol=1e-4, rtol=1e-4)
            torch.testing.assert_close(turned_b.distance, base.distance, atol=1e-4, rtol=1e-4)
            torch.testing.assert_close(turned_b.yaw, torch.roll(base.yaw, t, dims=1), atol=1e-4, rtol=1e-4)
            turned_a = net(torch.roll(a, t * STRIDE, dims=2), b)
            torch.testing.assert_close(turned_a.bearing, torch.roll(base.bearing, t, dims=1), atol=1e-4, rtol=1e-4)
            torch.testing.assert_close(turned_a.yaw, torch.roll(base.yaw, -t, dims=1), atol=1e-4, rtol=1e-4)
        # Late fusion makes no such promise: turning B moves its bearing logits.
        late = RelPoseNet("late", image_size=16, dim=16, width=8, hidden=16).eval()
        assert not torch.allclose(late(a, torch.roll(b, STRIDE, dims=2)).bearing, late(a, b).bearing, atol=1e-4)


def test_circular_correlation_and_alignment_match_their_definitions():
    torch.manual_seed(1)
    a, b, w = torch.randn(2, 5, 8), torch.randn(2, 5, 8), torch.softmax(torch.randn(2, 8), -1)
    direct = torch.stack([(a * torch.roll(b, -s, dims=-1)).sum((-2, -1)) for s in range(8)], -1)
    torch.testing.assert_close(circular_xcorr(a, b), direct, atol=1e-5, rtol=1e-5)
    aligned = sum(w[:, s, None, None] * torch.roll(b, -s, dims=-1) for s in range(8))
    torch.testing.assert_close(circular_align(b, w), aligned, atol=1e-5, rtol=1e-5)


def test_a_yaw_label_matches_the_shift_the_correlation_finds():
    """Features that are B's rolled by the yaw label's shift correlate best at that shift."""
    feats = torch.randn(1, 8, 32)
    for shift in (0, 5, 29):
        b = torch.roll(feats, shift, dims=-1)  # B's strip: the same directions ``shift`` columns further right
        assert int(circular_xcorr(feats, b).argmax()) == shift
    assert yaw_to_shift(shift_to_yaw(5.0, 32), 32) == pytest.approx(5.0)


def test_the_all_pairs_batch_gives_the_loss_of_pairs_taken_one_by_one():
    torch.manual_seed(2)
    rng = np.random.default_rng(2)
    n = 10
    bank = FrameBank(
        rng.integers(0, 256, (n, 16, 64, 3), dtype=np.uint8),
        np.column_stack([rng.uniform(0, 3, n), rng.uniform(0, 3, n), rng.uniform(-3, 3, n)]),
        np.array([0] * 6 + [1] * 4),
    )
    net = RelPoseNet("correlation", image_size=16, dim=16, width=8, hidden=16).eval()
    index = np.arange(n)
    i, j = band_pairs(bank, index, (0.0, 4.0))
    assert len(i) and (bank.scenes[i] == bank.scenes[j]).all() and (i != j).all()
    feats = net.encode(torch.from_numpy(bank.strips))
    batched, _ = relpose_loss(
        net.indexed_pair_logits(feats, torch.from_numpy(i), torch.from_numpy(j)),
        pair_targets(bank.poses[i], bank.poses[j], net.columns),
        net.max_distance,
    )
    one_by_one = []
    for p, q in zip(i, j, strict=True):
        logits = net(torch.from_numpy(bank.strips[[p]]), torch.from_numpy(bank.strips[[q]]))
        loss, _ = relpose_loss(logits, pair_targets(bank.poses[[p]], bank.poses[[q]], net.columns), net.max_distance)
        one_by_one.append(loss)
    torch.testing.assert_close(batched, torch.stack(one_by_one).mean(), atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("fusion", ["late", "mid", "correlation"])
def test_strips_prepared_once_score_their_pairs_as_the_gathered_pairs_do(fusion):
    """The all-pairs batch prepares each strip once (its unit columns, spectrum and projection) and gathers
    them per pair: the logits and the encoder's gradients are those of features gathered per pair."""
    torch.manual_seed(3)
    net = RelPoseNet(fusion, image_size=16, dim=16, width=8, hidden=16)
    strips = torch.randint(0, 256, (6, 16, 64, 3), dtype=torch.uint8)
    i, j = torch.tensor([0, 1, 2, 3, 0, 5, 5]), torch.tensor([1, 2, 3, 4, 5, 0, 2])
    grads = []
    for indexed in (True, False):
        net.zero_grad()
        feats = net.encode(strips)
        out = net.indexed_pair_logits(feats, i, j) if indexed else net.pair_logits(feats[i], feats[j])
        (out.bearing.square().mean() + out.yaw.sin().mean() + out.distance.mean()).backward()
        grads.append((out, [p.grad.clone() for p in net.encoder.parameters()]))
    (a, ga), (b, gb) = grads
    for x, y in ((a.bearing, b.bearing), (a.yaw, b.yaw), (a.distance, b.distance), *zip(ga, gb, strict=True)):
        torch.testing.assert_close(x, y, atol=1e-5, rtol=1e-4)


def test_band_pairs_keep_the_band_and_one_scene():
    poses = np.array([[0, 0, 0], [1, 0, 0], [3, 0, 0], [0.5, 0, 0]], float)
    bank = FrameBank(np.zeros((4, 8, 32, 3), np.uint8), poses, np.array([0, 0, 0, 1]))
    i, j = band_pairs(bank, np.arange(4), (0.9, 2.5))
    assert sorted(zip(i.tolist(), j.tolist(), strict=True)) == [(0, 1), (1, 0), (1, 2), (2, 1)]


def test_the_read_out_finds_the_labelled_bin():
    target = torch.tensor([3.3, 30.6])
    logits = torch.log(torch.softmax(-((torch.arange(32.0)[None] - target[:, None]) ** 2), -1) + 1e-9)
    logits[1] = torch.roll(torch.log(torch.softmax(-((torch.arange(32.0) - 16.6) ** 2), -1) + 1e-9), 14)
    np.testing.assert_allclose(circular_peak(logits).numpy(), [3.3, 30.6], atol=0.1)
    loss_right, _ = relpose_loss(
        type("L", (), {"bearing": logits, "yaw": logits, "distance": torch.zeros(2, 32)})(),
        PairTargets(target, target, torch.tensor([2.0, 2.0])),
        5.0,
    )
    loss_wrong, _ = relpose_loss(
        type("L", (), {"bearing": logits, "yaw": logits, "distance": torch.zeros(2, 32)})(),
        PairTargets(target + 10, target + 10, torch.tensor([2.0, 2.0])),
        5.0,
    )
    assert loss_right < loss_wrong


def test_the_probes_read_a_relpose_checkpoints_strip_encoder_one_view_at_a_time(tmp_path):
    from pipeline.checkpoints.files import load_encoder, save_checkpoint

    torch.manual_seed(3)
    net = RelPoseNet("correlation", image_size=64, dim=16, width=8, hidden=16).eval()
    save_checkpoint(tmp_path, 0, net)
    encoder, spec = load_encoder(tmp_path / "checkpoints" / "ckpt_000000")
    assert spec["name"] == "relpose_strip" and encoder.feature_dim == 32
    views = torch.randint(0, 256, (2, 64, 64, 3), dtype=torch.uint8)
    with torch.no_grad():
        columns = net.encode(views)  # a single view read as a (narrow) strip: the same weights, the same columns
        probed = encoder(views.permute(0, 3, 1, 2).float() / 255.0)
    torch.testing.assert_close(probed, torch.cat([columns.mean(-1), columns.amax(-1)], dim=1))
