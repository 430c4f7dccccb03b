"""Seeded augmentation: episodic vs per-frame draws, reproducibility, actor/learner replay, torchvision."""

from __future__ import annotations

import pytest
import torch
from torchvision.transforms.v2 import functional as TF

from pipeline.algos.augment import RECENT_DRAWS, AugParams, StrongAugment, WeakAugment, crop_boxes, stream_seed
from pipeline.config import ConfigError

T, V, SIZE = 6, 4, 64


def _frames(seed: int = 0, t: int = T) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (t, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=g)


def test_stream_seed_is_a_fixed_function_of_the_integers():
    # Pinned: a change here would silently change every stored dataset's augmentation.
    assert stream_seed(0, 0) == 12035550249420947055
    assert stream_seed(-1, 3) == stream_seed((1 << 64) - 1, 3)
    assert len({stream_seed(s, t) for s in range(20) for t in range(20)}) == 400


@pytest.mark.parametrize("cls", [WeakAugment, StrongAugment])
def test_episodic_params_are_the_same_at_every_step(cls):
    aug = cls("episodic")
    first = aug.params_for_step(7, 0)
    assert tuple(first.shape) == (V,)
    assert all(aug.params_for_step(7, t).equal(first) for t in range(1, 50))
    assert not aug.params_for_step(8, 0).equal(first)  # another episode, another draw
    views = first.factors  # views are drawn independently (section 4.4 does it per frame, we do for weak too)
    assert not torch.equal(views[0], views[1])


@pytest.mark.parametrize("cls", [WeakAugment, StrongAugment])
def test_inconsistent_params_differ_per_frame_and_are_reproducible(cls):
    aug = cls("inconsistent")
    steps = [aug.params_for_step(7, t) for t in range(10)]
    assert all(not steps[t].equal(steps[t + 1]) for t in range(9))
    again = cls("inconsistent")  # a fresh object (another process) gets the same numbers from the seed
    assert all(again.params_for_step(7, t).equal(steps[t]) for t in range(10))
    episode = aug.params_for_episode(7, 10)
    assert tuple(episode.shape) == (10, V)
    assert all(episode[t].equal(steps[t]) for t in range(10))
    with pytest.raises(ValueError, match="num_frames"):
        aug.params_for_episode(7, None)


def test_episodic_episode_params_broadcast_over_time():
    aug = WeakAugment("episodic")
    episode = aug.params_for_episode(3, None)
    assert tuple(episode.shape) == (1, V)
    assert episode[0].equal(aug.params_for_step(3, 123))


@pytest.mark.parametrize("cls", [WeakAugment, StrongAugment])
@pytest.mark.parametrize("mode", ["episodic", "inconsistent"])
def test_actor_step_by_step_equals_learner_replay(cls, mode):
    """What an actor applies at step t (one panorama) equals what the learner gets for the (B, T) batch."""
    aug = cls(mode)
    seeds = [11, 12]
    episodes = torch.stack([_frames(0), _frames(1)])  # (B, T, V, 3, H, W)
    learner = aug.apply(episodes, aug.params_for_episodes(seeds, T))
    assert learner.shape == episodes.shape and learner.dtype == torch.float32
    for b, seed in enumerate(seeds):
        for t in range(T):
            actor = aug.apply(episodes[b, t], aug.params_for_step(seed, t))
            torch.testing.assert_close(actor, learner[b, t], atol=1e-6, rtol=0)
    # N actors in lock-step, each at its own episode and step, also agree
    both = aug.apply(episodes[:, 2], aug.params_for_steps(seeds, [2, 2]))
    torch.testing.assert_close(both, learner[:, 2], atol=1e-6, rtol=0)


def test_episodic_augmentation_is_visibly_the_same_transform_over_time():
    """A static scene stays identical through an episodic episode and changes per frame when inconsistent."""
    static = _frames(0, t=1).expand(T, -1, -1, -1, -1)
    epi = WeakAugment("episodic")
    out = epi.apply(static, epi.params_for_episode(5, T))
    assert all(torch.equal(out[0], out[t]) for t in range(T))
    inc = WeakAugment("inconsistent")
    out = inc.apply(static, inc.params_for_episode(5, T))
    assert not torch.equal(out[0], out[1])


def test_none_mode_only_converts_to_float():
    aug = WeakAugment("none")
    frames = _frames()
    assert aug.params_for_step(1, 0) is None and aug.params_for_episode(1, T) is None
    torch.testing.assert_close(aug.apply(frames, None), frames.float() / 255.0)


def test_crop_boxes_respect_the_scale_ranges():
    g = torch.Generator().manual_seed(0)
    for aug, low in ((StrongAugment(), 0.2), (WeakAugment(), 0.8)):
        p = aug.sample((2000,), g)
        top, left, h, w = p.crop.unbind(-1)
        assert (top >= 0).all() and (left >= 0).all() and (top + h <= SIZE).all() and (left + w <= SIZE).all()
        frac = (h * w).double() / SIZE**2
        assert frac.min() >= low - 0.05 and frac.max() <= 1.0  # rounding to whole pixels
    # torchvision rejects tries whose box does not fit, so big areas at extreme ratios fall out and the mean
    # drops below the middle of the range; for the weak range almost every try fits.
    assert frac.mean() == pytest.approx(0.9, abs=0.03)


def test_strong_augmentation_probabilities():
    p = StrongAugment().sample((4000,), torch.Generator().manual_seed(1))
    assert p.jitter.float().mean().item() == pytest.approx(0.8, abs=0.03)
    assert p.gray.float().mean().item() == pytest.approx(0.2, abs=0.03)
    assert p.blur.float().mean().item() == pytest.approx(0.5, abs=0.03)
    assert p.flip.float().mean().item() == pytest.approx(0.5, abs=0.03)
    assert p.sigma.min() >= 0.1 and p.sigma.max() <= 2.0
    assert p.factors[:, 3].abs().max() <= 0.4 and p.factors[:, :3].min() >= 0.6 and p.factors[:, :3].max() <= 1.4


def _fixed_params(**overrides) -> AugParams:
    base = {
        "crop": torch.tensor([[3, 5, 50, 57]]),
        "jitter": torch.tensor([True]),
        "factors": torch.tensor([[1.2, 0.8, 1.1, 0.1]]),
        "order": torch.tensor([[0, 1, 2, 3]]),
        "gray": torch.tensor([False]),
        "blur": torch.tensor([False]),
        "sigma": torch.tensor([1.0]),
        "flip": torch.tensor([False]),
    }
    base.update(overrides)
    return AugParams(**base)


def test_weak_augmentation_matches_torchvision_formulas():
    """Appendix B names torchvision's RandomResizedCrop and ColorJitter; with the same parameters we agree."""
    x = torch.rand(1, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(0))
    out = WeakAugment().apply(x, _fixed_params())
    ref = TF.resized_crop(x[0], 3, 5, 50, 57, [SIZE, SIZE], antialias=True)
    ref = TF.adjust_hue(TF.adjust_saturation(TF.adjust_contrast(TF.adjust_brightness(ref, 1.2), 0.8), 1.1), 0.1)
    torch.testing.assert_close(out[0], ref, atol=5e-5, rtol=0)  # hue round trips differ by float rounding
    reversed_order = _fixed_params(order=torch.tensor([[3, 2, 1, 0]]), crop=torch.tensor([[0, 0, SIZE, SIZE]]))
    out = WeakAugment().apply(x, reversed_order)
    ref = TF.adjust_brightness(TF.adjust_contrast(TF.adjust_saturation(TF.adjust_hue(x[0], 0.1), 1.1), 0.8), 1.2)
    torch.testing.assert_close(out[0], ref, atol=5e-5, rtol=0)


def test_strong_augmentation_matches_torchvision_formulas():
    x = torch.rand(1, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(0))
    params = _fixed_params(
        jitter=torch.tensor([False]),
        gray=torch.tensor([True]),
        blur=torch.tensor([True]),
        sigma=torch.tensor([1.3]),
        flip=torch.tensor([True]),
    )
    out = StrongAugment().apply(x, params)
    ref = TF.resized_crop(x[0], 3, 5, 50, 57, [SIZE, SIZE], antialias=True)
    ref = TF.rgb_to_grayscale(ref, num_output_channels=3)
    ref = TF.gaussian_blur(ref, [11, 11], [1.3, 1.3])
    ref = TF.horizontal_flip(ref)
    # kornia's grayscale weighs red 0.299, torchvision's 0.2989: up to 1e-4 apart
    torch.testing.assert_close(out[0], ref, atol=2e-4, rtol=0)


def test_full_crop_without_jitter_is_the_identity():
    x = torch.rand(2, 3, SIZE, SIZE)
    params = _fixed_params(crop=torch.tensor([[0, 0, SIZE, SIZE]]), jitter=torch.tensor([False]))
    assert torch.equal(StrongAugment().apply(x, params.reshape(1).unsqueeze(0).reshape(1)), x)


def test_bad_inputs_fail_clearly():
    aug = WeakAugment()
    with pytest.raises(ValueError, match="image_size"):
        aug.apply(torch.zeros(1, 3, 32, 32), aug.params_for_step(0, 0)[:1])
    with pytest.raises(ValueError, match="broadcast"):
        aug.apply(torch.zeros(3, 3, SIZE, SIZE), aug.params_for_step(0, 0))
    with pytest.raises(ConfigError, match="mode"):
        WeakAugment("sometimes")


@pytest.mark.parametrize("mode", ["episodic", "inconsistent", "none"])
def test_mask_skips_padding_without_changing_real_frames(mode):
    aug = WeakAugment(mode)
    episodes = torch.stack([_frames(0), _frames(1)])
    mask = torch.tensor([[1, 1, 1, 1, 1, 1], [1, 1, 0, 0, 0, 0]], dtype=torch.bool)
    params = aug.params_for_episodes([3, 4], T)
    full = aug.apply(episodes, params)
    masked = aug.apply(episodes, params, mask=mask)
    torch.testing.assert_close(masked[mask], full[mask], atol=1e-6, rtol=0)
    assert (masked[~mask] == 0).all()
    with pytest.raises(ValueError, match="mask"):
        aug.apply(episodes, params, mask=mask[:, :3])


@pytest.mark.parametrize("cls", [WeakAugment, StrongAugment])
@pytest.mark.parametrize("mode", ["episodic", "inconsistent"])
def test_batched_apply_agrees_with_the_per_image_reference(cls, mode):
    """``apply``'s grouping by draw, crop and colour order gives, image by image, what the plain reference
    ``augment_one`` gives for that image and its own draw, padded frames left out."""
    aug = cls(mode)
    episodes = torch.stack([_frames(2), _frames(3)])  # (B, T, V, 3, H, W)
    params = aug.params_for_episodes([21, 22], T)  # (B, 1, V) episodic, (B, T, V) inconsistent
    mask = torch.tensor([[1, 1, 1, 1, 1, 1], [1, 1, 1, 0, 0, 0]], dtype=torch.bool)
    batched = aug.apply(episodes, params, mask=mask)
    x = episodes.float() / 255.0
    seen = {"crop": 0, "jitter": 0, "gray": 0, "blur": 0, "flip": 0}
    for b in range(2):
        for t in range(T):
            for v in range(V):
                if not mask[b, t]:
                    assert (batched[b, t, v] == 0).all()
                    continue
                p = params[b, t if mode == "inconsistent" else 0, v]
                torch.testing.assert_close(batched[b, t, v], aug.augment_one(x[b, t, v], p), atol=1e-6, rtol=0)
                seen["crop"] += int(tuple(p.crop[2:].tolist()) != (SIZE, SIZE))
                for name in ("jitter", "gray", "blur", "flip"):
                    seen[name] += int(getattr(p, name))
    # The draws exercised every branch the augmentation has (weak: crop and jitter only).
    used = ("crop", "jitter", "gray", "blur", "flip") if cls is StrongAugment else ("crop", "jitter")
    assert all(seen[name] > 0 for name in used), seen


def test_reference_matches_torchvision_formulas_too():
    """The reference is itself pinned to torchvision with fixed parameters (as the batched path is above)."""
    x = torch.rand(3, SIZE, SIZE, generator=torch.Generator().manual_seed(0))
    out = WeakAugment().augment_one(x, _fixed_params()[0])
    ref = TF.resized_crop(x, 3, 5, 50, 57, [SIZE, SIZE], antialias=True)
    ref = TF.adjust_hue(TF.adjust_saturation(TF.adjust_contrast(TF.adjust_brightness(ref, 1.2), 0.8), 1.1), 0.1)
    torch.testing.assert_close(out, ref, atol=5e-5, rtol=0)


def test_crop_boxes_fall_back_to_torchvisions_centre_crop():
    """No try fits (a tall box at full area in a landscape image): torchvision's clamped centre crop, exactly."""
    from torchvision.transforms import RandomResizedCrop

    g = torch.Generator().manual_seed(0)
    u = torch.rand(50, 10, 4, generator=g, dtype=torch.float64)
    for (height, width), ratio in (((64, 48), (0.2, 0.3)), ((48, 64), (3.0, 4.0))):
        box = torch.stack(crop_boxes(u[..., 0], u[..., 1], u[..., 2], u[..., 3], height, width, (1.0, 1.0), ratio), 1)
        expected = RandomResizedCrop.get_params(torch.empty(3, height, width), [1.0, 1.0], list(ratio))
        assert (box == torch.tensor(expected)).all(), (box[0], expected)


def test_kept_draws_are_the_draws_and_stay_bounded():
    """An actor's per-step draws come from a bounded store of recent ones: the same numbers as drawing afresh
    (episodic: one draw for every step of the episode), and never more than RECENT_DRAWS of them."""
    episodic = WeakAugment("episodic")
    first = episodic.params_for_step(5, 0)
    assert episodic.params_for_step(5, 7) is first
    assert first.equal(WeakAugment("episodic").params_for_step(5, 3))
    inconsistent = WeakAugment("inconsistent")
    for t in range(RECENT_DRAWS + 10):
        inconsistent.params_for_step(1, t)
    assert len(inconsistent._recent) == RECENT_DRAWS
    assert inconsistent.params_for_step(1, 3).equal(WeakAugment("inconsistent").params_for_step(1, 3))
    assert not inconsistent.params_for_step(1, 3).equal(inconsistent.params_for_step(1, 4))
