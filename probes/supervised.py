"""The supervised upper reference: the same encoder architecture trained end to end on probe-train.

The paper's top row is an ImageNet-pretrained encoder (Table 2), which cannot be had here (nothing is
downloaded). Instead we train the probed architecture from scratch with labels, with exactly the linear probe's
recipe (appendix D: Adam 1e-3, cosine annealing, RandomResizedCrop + flip, early stopping on validation top-1),
so the row says how well this architecture can tell our rooms apart at all when it is told what to look for.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.models import build_encoder
from probes.dataset import ProbeDataset
from probes.linear import ProbeConfig, ProbeResult, fit_classifier


class EncoderClassifier(nn.Module):
    """Encoder -> average-pooled features -> linear layer, all trainable."""

    def __init__(self, encoder: nn.Module, num_classes: int) -> None:
        super().__init__()
        self.encoder = encoder
        self.head = nn.Linear(encoder.feature_dim, num_classes)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(images))


def supervised_reference(
    spec: dict,
    data: ProbeDataset,
    cfg: ProbeConfig,
    desc: str = "supervised",
    progress: bool = True,
    seed: int | None = None,
) -> ProbeResult:
    """Build a fresh encoder from ``spec`` (``name``, ``image_size`` and its kwargs) and train it end to end."""
    seed = cfg.seed if seed is None else seed
    kwargs = {k: v for k, v in spec.items() if k not in ("name", "image_size")}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        encoder = build_encoder(spec["name"], image_size=spec["image_size"], **kwargs)
        model = EncoderClassifier(encoder, len(data.classes))
    return fit_classifier(model, list(model.parameters()), data, spec["image_size"], cfg, desc, progress, seed)
