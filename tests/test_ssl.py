"""The SSL auxiliary loss (section 4.4): InfoNCE on known answers, the EMA update, the full panorama loss."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from pipeline.algos.augment import StrongAugment
from pipeline.algos.ssl import MomentumContrast, SSLConfig, ema_update, encode_panorama, info_nce, ssl_loss
from pipeline.config import ConfigError
from pipeline.models.encoders import build_encoder


def test_info_nce_hand_computed_two_by_two():
    q = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    # logits = [[1, 0], [0, 1]] at temperature 1: loss = -log(e / (e + 1)) = log(1 + 1/e)
    out = info_nce(q, q.clone(), temperature=1.0)
    assert out.loss.item() == pytest.approx(math.log(1 + math.exp(-1)), abs=1e-6)
    assert out.accuracy.item() == 1.0


def test_info_nce_identical_pairs_are_solved_and_shuffled_pairs_are_not():
    z = torch.randn(64, 128, generator=torch.Generator().manual_seed(0))
    same = info_nce(z, 3.0 * z, temperature=0.01)  # scale must not matter: both sides are L2-normalised
    assert same.accuracy.item() == 1.0
    assert same.loss.item() < 1e-4
    derangement = torch.roll(torch.arange(64), 1)
    shuffled = info_nce(z, z[derangement], temperature=0.07)
    assert shuffled.accuracy.item() == 0.0
    assert shuffled.loss.item() > math.log(64)  # worse than chance


def test_ema_update_moves_target_towards_online():
    online, target = nn.Linear(3, 2), nn.Linear(3, 2)
    nn.init.constant_(online.weight, 1.0)
    nn.init.constant_(online.bias, 1.0)
    nn.init.zeros_(target.weight)
    nn.init.zeros_(target.bias)
    ema_update(target, online, momentum=0.9)
    torch.testing.assert_close(target.weight, torch.full((2, 3), 0.1))
    ema_update(target, online, momentum=0.9)
    torch.testing.assert_close(target.bias, torch.full((2,), 0.19))  # 0.9 * 0.1 + 0.1 * 1
    ema_update(target, online, momentum=1.0)
    torch.testing.assert_close(target.bias, torch.full((2,), 0.19))  # momentum 1 freezes the target


def test_momentum_contrast_starts_as_a_copy_and_keeps_no_gradient():
    encoder = build_encoder("small_cnn")
    ssl = MomentumContrast(encoder, SSLConfig())
    assert ssl.momentum == 0.999
    for t, o in zip(ssl.target_encoder.parameters(), encoder.parameters(), strict=True):
        assert torch.equal(t, o) and not t.requires_grad
    assert all(p.requires_grad for p in ssl.projection.parameters())
    assert not any(p.requires_grad for p in ssl.target_projection.parameters())
    # The online encoder is not registered inside: an optimiser over agent + ssl holds it once.
    assert not any(p is q for p in ssl.parameters() for q in encoder.parameters())
    with torch.no_grad():
        for p in encoder.parameters():
            p.add_(1.0)
    before = [p.clone() for p in ssl.target_encoder.parameters()]
    ssl.update_target(encoder)
    for b, t, o in zip(before, ssl.target_encoder.parameters(), encoder.parameters(), strict=True):
        torch.testing.assert_close(t, 0.999 * b + 0.001 * o)


def _panoramas(b: int = 6) -> torch.Tensor:
    return torch.randint(0, 256, (b, 4, 3, 64, 64), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))


def test_ssl_loss_trains_the_online_branch_only_and_is_seeded():
    torch.manual_seed(0)
    encoder = build_encoder("small_cnn")
    ssl = MomentumContrast(encoder, SSLConfig())
    augment = StrongAugment(mode="inconsistent")
    x = _panoramas()
    out = ssl_loss(x, encoder, ssl, augment, torch.Generator().manual_seed(3), temperature=0.07)
    assert out.loss.ndim == 0 and torch.isfinite(out.loss)
    assert 0.0 <= out.accuracy.item() <= 1.0
    out.loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder.parameters())
    assert all(p.grad is not None for p in ssl.projection.parameters())
    assert all(p.grad is None for p in ssl.target_encoder.parameters())
    again = ssl_loss(x, encoder, ssl, augment, torch.Generator().manual_seed(3), temperature=0.07)
    assert again.loss.item() == pytest.approx(out.loss.item(), abs=1e-6)
    other = ssl_loss(x, encoder, ssl, augment, torch.Generator().manual_seed(4), temperature=0.07)
    assert other.loss.item() != pytest.approx(out.loss.item(), abs=1e-6)


def test_ssl_loss_views_are_two_independent_draws_one_call_each_would_give():
    torch.manual_seed(0)
    encoder = build_encoder("small_cnn").eval()
    ssl = MomentumContrast(encoder, SSLConfig()).eval()
    augment = StrongAugment(mode="inconsistent")
    x = _panoramas()
    out = ssl_loss(x, encoder, ssl, augment, torch.Generator().manual_seed(5), temperature=0.07)
    generator = torch.Generator().manual_seed(5)  # the reference: each copy drawn and applied on its own
    x1 = augment.apply(x, augment.sample(x.shape[:2], generator))
    x2 = augment.apply(x, augment.sample(x.shape[:2], generator))
    assert not torch.equal(x1, x2)  # the copies are independent draws
    z1 = ssl.projection(encode_panorama(encoder, x1))
    z2 = ssl.target_projection(encode_panorama(ssl.target_encoder, x2))
    assert out.loss.item() == info_nce(z1, z2, 0.07).loss.item()


def test_encode_panorama_averages_the_views():
    encoder = build_encoder("small_cnn")
    x = _panoramas(2)
    per_view = encoder(x.flatten(0, 1)).view(2, 4, -1)
    torch.testing.assert_close(encode_panorama(encoder, x), per_view.mean(1))


def test_ssl_loss_needs_negatives_and_config_is_validated():
    encoder = build_encoder("small_cnn")
    ssl = MomentumContrast(encoder)
    with pytest.raises(ValueError, match="negatives"):
        ssl_loss(_panoramas(1), encoder, ssl, StrongAugment(), torch.Generator().manual_seed(0))
    with pytest.raises(ConfigError, match="ssl.temperature"):
        SSLConfig(temperature=0.0)
