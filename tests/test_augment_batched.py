"""The batched strong augmentation: one crop-resize call for a batch of per-image boxes, and a jitter that never
touches the caller's images. tests/test_augment.py holds it to the per-image reference."""

import torch
from torch.nn import functional as F

from pipeline.learn.augment import StrongAugment, resized_crops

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
