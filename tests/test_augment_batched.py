"""The batched strong augmentation: one crop-resize call for a batch of per-image boxes, and a jitter that never
touches the caller's images. tests/test_augment.py holds it to the per-image reference."""

from contextlib import nullcontext

import pytest
import torch
from torch.nn import functional as F

from pipeline.algos.augment import StrongAugment, WeakAugment, _chunks, resized_crops
from pipeline.algos.tasks import episode_frames
from pipeline.threads import augment_threads, fine_grained_ops, one_thread

SIZE = 64


def test_resized_crops_match_one_interpolate_per_image():
    g = torch.Generator().manual_seed(0)
    boxes = StrongAugment().sample((300,), g).crop
    edges = torch.tensor([[0, 0, SIZE, SIZE], [0, 0, 1, 1], [SIZE - 1, SIZE - 1, 1, 1], [0, 40, SIZE, 24]])
    boxes = torch.cat([boxes, edges])
    x = torch.rand(len(boxes), 3, SIZE, SIZE, generator=g)
    batched = resized_crops(x, boxes, SIZE)
    for i, (top, left, h, w) in enumerate(boxes.tolist()):
        patch = x[i : i + 1, :, top : top + h, left : left + w]
        ref = F.interpolate(patch, size=(SIZE, SIZE), mode="bilinear", align_corners=False, antialias=True)[0]
        torch.testing.assert_close(batched[i], ref, atol=1e-6, rtol=0)


def test_apply_leaves_the_callers_float_images_alone():
    aug = StrongAugment("inconsistent")
    x = torch.rand(8, 4, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(1))
    before = x.clone()
    out = aug.apply(x, aug.sample((8, 4), torch.Generator().manual_seed(2)))
    assert torch.equal(x, before) and not torch.equal(out, x)


def test_chunks_cover_every_image_once_and_split_only_large_groups():
    sizes = [5, 5, 40, 3, 70, 1]
    chunks = _chunks(sizes, 32)
    assert [i for a, b in chunks for i in range(a, b)] == list(range(sum(sizes)))
    assert all(0 < b - a <= 32 for a, b in chunks)
    assert chunks[0] == (0, 10)  # the two small groups share a chunk
    assert _chunks([], 32) == [] and _chunks([32, 32], 32) == [(0, 32), (32, 64)]


def test_packed_frames_augment_as_the_padded_batch_does():
    """The learner augments only the real frames, packed, with one draw per frame: the same pixels as the
    padded batch with its mask, and a minibatch's frames come out in the order the padded path packs them."""
    aug = WeakAugment("episodic")
    g = torch.Generator().manual_seed(3)
    images = torch.randint(0, 256, (3, 5, 4, 3, SIZE, SIZE), dtype=torch.uint8, generator=g)
    mask = torch.tensor([[1, 1, 1, 0, 0], [1, 1, 1, 1, 1], [1, 0, 0, 0, 0]], dtype=torch.bool)
    params = aug.params_for_episodes([11, 12, 13], 5)  # (B, 1, V): one draw per episode and view
    padded = aug.apply(images, params, mask)
    rows, _ = mask.nonzero(as_tuple=True)
    packed = aug.apply(images[mask], params[rows, torch.zeros_like(rows)])
    assert torch.equal(packed, padded[mask])
    idx = torch.tensor([2, 0])
    assert torch.equal(episode_frames(packed, mask, idx), padded[idx][mask[idx]])
    assert episode_frames(packed, mask, torch.arange(3)) is packed


@pytest.mark.parametrize("policy", ["PASSIVE", "ACTIVE", None])
@pytest.mark.parametrize("setting", [None, "one", "all"])
def test_fine_grained_ops_follow_the_setting_not_the_wait_policy(monkeypatch, policy, setting):
    """One intra-op thread by default and under augment_threads("one"), all of them under "all", whatever
    OMP_WAIT_POLICY says."""
    if policy is None:
        monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    else:
        monkeypatch.setenv("OMP_WAIT_POLICY", policy)
    expected = 2 if setting == "all" else 1
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with one_thread():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        with nullcontext() if setting is None else augment_threads(setting):
            with fine_grained_ops():
                assert torch.get_num_threads() == expected
            assert torch.get_num_threads() == 2
            seen = []
            aug = WeakAugment()
            inner = aug._apply
            monkeypatch.setattr(aug, "_apply", lambda *a: seen.append(torch.get_num_threads()) or inner(*a))
            aug.apply(torch.zeros(2, 3, SIZE, SIZE, dtype=torch.uint8), aug.sample((2,), torch.Generator()))
            assert seen == [expected]  # the augmentation ran inside fine_grained_ops
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_an_unknown_augment_threads_setting_is_refused():
    with pytest.raises(ValueError, match="augment_threads"), augment_threads("many"):
        pass
