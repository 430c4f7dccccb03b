"""Linear probe: a frozen encoder, its average-pooled features, one trained linear layer (paper appendix D).

Appendix D: 60 epochs, Adam with lr 1e-3, cosine annealing, RandomResizedCrop and RandomHorizontalFlip from
torchvision, early stopping on validation top-1. We follow it, with two things said out loud:

- Features are recomputed from a fresh augmentation of every image in every epoch (nothing is cached), which is
  what the torchvision transforms in the paper's loader do; the encoder runs under ``no_grad`` and is never given
  to the optimizer, so its weights stay bit-identical.
- "Early stopping on validation top-1" selects the epoch with the best validation top-1 (and stops once it has
  not improved for ``patience`` epochs); as in the paper, the validation set is also the one reported.

The training loop is shared with :mod:`probes.supervised`, which trains the same architecture end to end.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from pipeline.algos.augment import crop_boxes
from probes.config import ProbeConfig
from probes.dataset import ProbeDataset, ProbeSplit


@dataclass
class ProbeResult:
    """Validation metrics of the selected epoch, and how training went."""

    top1: float
    top5: float
    per_class: dict[str, float | None]  # None for a class with no validation images
    confusion: list[list[int]]  # rows: true class, columns: predicted class
    best_epoch: int
    epochs_run: int
    history: list[dict[str, float]] = field(default_factory=list)
    train_images_per_s: float = 0.0
    seconds: float = 0.0


# ---- augmentation -----------------------------------------------------------------------------------------


class RandomResizedCropFlip(nn.Module):
    """torchvision's RandomResizedCrop + RandomHorizontalFlip, drawn per image, as one batched ``grid_sample``.

    The crop box follows torchvision's ``RandomResizedCrop.get_params`` (10 tries of area and log-ratio, then a
    centre crop with the ratio clamped), drawn by the one implementation, :func:`pipeline.algos.augment.crop_boxes`;
    the flip is a negative x scale of the same affine map, so a batch costs one bilinear resampling. Draws come
    from the generator passed in, never from global RNG state.
    """

    TRIES = 10  # torchvision's get_params

    def __init__(self, size: int, scale: tuple[float, float], ratio: tuple[float, float], flip_prob: float):
        super().__init__()
        self.size = size
        self.scale = scale
        self.ratio = ratio
        self.flip_prob = flip_prob

    def boxes(self, n: int, height: int, width: int, gen: torch.Generator) -> torch.Tensor:
        """(n, 4) float64 crop boxes (top, left, h, w) in pixels, as torchvision draws them: per try, uniforms
        for area, ratio, top and left."""
        u = torch.rand(n, self.TRIES, 4, generator=gen, dtype=torch.float64)
        box = crop_boxes(u[..., 0], u[..., 1], u[..., 2], u[..., 3], height, width, self.scale, self.ratio)
        return torch.stack(box, 1).double()

    def forward(self, images: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        """Float (N, 3, H, W) in [0, 1] -> augmented (N, 3, size, size)."""
        n, _, height, width = images.shape
        top, left, h, w = self.boxes(n, height, width, gen).float().unbind(1)
        flip = torch.rand(n, generator=gen) < self.flip_prob
        theta = torch.zeros(n, 2, 3)
        theta[:, 0, 0] = (w / width) * torch.where(flip, -1.0, 1.0)
        theta[:, 0, 2] = (2 * left + w) / width - 1  # box centre in normalised coordinates (align_corners=False)
        theta[:, 1, 1] = h / height
        theta[:, 1, 2] = (2 * top + h) / height - 1
        grid = F.affine_grid(theta, [n, 3, self.size, self.size], align_corners=False)
        return F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=False)


def to_input(images: torch.Tensor, size: int) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> float (N, 3, size, size) in [0, 1]: the un-augmented validation view."""
    x = images.permute(0, 3, 1, 2).float().div_(255.0)
    if x.shape[-1] != size or x.shape[-2] != size:
        x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    return x


# ---- models -----------------------------------------------------------------------------------------------


class FrozenEncoderClassifier(nn.Module):
    """Frozen encoder -> average-pooled features -> linear layer. Only ``head`` has trainable parameters."""

    def __init__(self, encoder: nn.Module, num_classes: int) -> None:
        super().__init__()
        self.encoder = encoder.eval().requires_grad_(False)
        self.head = nn.Linear(encoder.feature_dim, num_classes)

    def train(self, mode: bool = True) -> FrozenEncoderClassifier:
        super().train(mode)
        self.encoder.eval()  # frozen means frozen: no norm layer may update statistics in train mode
        return self

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            features = self.encoder(images)
        return self.head(features)


# ---- metrics ----------------------------------------------------------------------------------------------


def topk_accuracy(logits: torch.Tensor, labels: torch.Tensor, k: int) -> float:
    k = min(k, logits.shape[1])
    hits = (logits.topk(k, dim=1).indices == labels[:, None]).any(1)
    return float(hits.float().mean())


def confusion_matrix(pred: torch.Tensor, labels: torch.Tensor, num_classes: int) -> np.ndarray:
    flat = labels.long() * num_classes + pred.long()
    return torch.bincount(flat, minlength=num_classes**2).reshape(num_classes, num_classes).numpy()


def per_class_accuracy(confusion: np.ndarray, classes: tuple[str, ...]) -> dict[str, float | None]:
    totals = confusion.sum(1)
    return {c: (float(confusion[i, i] / totals[i]) if totals[i] else None) for i, c in enumerate(classes)}


@torch.no_grad()
def predict(model: nn.Module, images: torch.Tensor, size: int, batch_size: int) -> torch.Tensor:
    """Logits for uint8 (N, H, W, 3) images, in batches, with the model in eval mode."""
    model.eval()
    return torch.cat([model(to_input(images[i : i + batch_size], size)) for i in range(0, len(images), batch_size)])


# ---- training ---------------------------------------------------------------------------------------------


def fit_classifier(
    model: nn.Module,
    trainable: list[nn.Parameter],
    data: ProbeDataset,
    size: int,
    cfg: ProbeConfig,
    desc: str = "probe",
    progress: bool = True,
    seed: int | None = None,
) -> ProbeResult:
    """Train ``trainable`` (the head, or everything) on probe-train; keep the epoch with the best val top-1."""
    from tqdm import tqdm

    seed = cfg.seed if seed is None else seed
    torch.set_num_threads(cfg.threads)
    gen = torch.Generator().manual_seed(seed)
    augment = RandomResizedCropFlip(size, cfg.crop_scale, cfg.crop_ratio, cfg.flip_prob)
    optimizer = torch.optim.Adam(trainable, lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(data.train) / cfg.batch_size)
    # Cosine annealing over the whole schedule (appendix D), stepped per batch.
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=cfg.epochs * steps_per_epoch)
    train_x = torch.from_numpy(data.train.images)
    train_y = torch.from_numpy(data.train.labels)
    val_x, val_y = torch.from_numpy(data.val.images), torch.from_numpy(data.val.labels)
    best: tuple[float, int, dict] | None = None
    history: list[dict[str, float]] = []
    train_seconds, seen, start = 0.0, 0, time.perf_counter()
    bar = tqdm(range(cfg.epochs), desc=desc, unit="epoch", disable=not progress, dynamic_ncols=True)
    for epoch in bar:
        t0 = time.perf_counter()
        loss = _train_epoch(model, augment, optimizer, scheduler, train_x, train_y, cfg.batch_size, gen)
        train_seconds += time.perf_counter() - t0
        seen += len(train_x)
        logits = predict(model, val_x, size, cfg.batch_size)
        top1 = topk_accuracy(logits, val_y, 1)
        history.append({"epoch": epoch, "loss": loss, "val_top1": top1, "val_top5": topk_accuracy(logits, val_y, 5)})
        if best is None or top1 > best[0]:
            best = (top1, epoch, copy.deepcopy({k: v for k, v in model.state_dict().items()}))
        bar.set_postfix(loss=f"{loss:.3f}", val_top1=f"{top1:.3f}", best=f"{best[0]:.3f}")
        if cfg.patience and epoch - best[1] >= cfg.patience:
            break
    bar.close()
    assert best is not None
    model.load_state_dict(best[2])
    result = evaluate(model, data.val, data.classes, size, cfg.batch_size)
    result.best_epoch, result.epochs_run, result.history = best[1], len(history), history
    result.train_images_per_s = seen / max(train_seconds, 1e-9)
    result.seconds = time.perf_counter() - start
    return result


def _train_epoch(
    model: nn.Module,
    augment: RandomResizedCropFlip,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    images: torch.Tensor,
    labels: torch.Tensor,
    batch_size: int,
    gen: torch.Generator,
) -> float:
    """One pass over probe-train in a fresh order with fresh augmentations; returns the mean loss."""
    model.train()
    order = torch.randperm(len(images), generator=gen)
    total, count = 0.0, 0
    for i in range(0, len(order), batch_size):
        index = order[i : i + batch_size]
        x = augment(images[index].permute(0, 3, 1, 2).float().div_(255.0), gen)
        loss = F.cross_entropy(model(x), labels[index])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        scheduler.step()
        total += float(loss.detach()) * len(index)
        count += len(index)
    return total / max(count, 1)


def evaluate(model: nn.Module, split: ProbeSplit, classes: tuple[str, ...], size: int, batch: int) -> ProbeResult:
    """Top-1, top-5, per-class accuracy and the confusion matrix on a split."""
    labels = torch.from_numpy(split.labels)
    logits = predict(model, torch.from_numpy(split.images), size, batch)
    confusion = confusion_matrix(logits.argmax(1), labels, len(classes))
    return ProbeResult(
        top1=topk_accuracy(logits, labels, 1),
        top5=topk_accuracy(logits, labels, 5),
        per_class=per_class_accuracy(confusion, classes),
        confusion=confusion.tolist(),
        best_epoch=-1,
        epochs_run=0,
    )


def linear_probe(
    encoder: nn.Module,
    data: ProbeDataset,
    cfg: ProbeConfig,
    desc: str = "linear probe",
    progress: bool = True,
    seed: int | None = None,
) -> ProbeResult:
    """Freeze ``encoder`` and train a linear classifier on its average-pooled features (appendix D)."""
    seed = cfg.seed if seed is None else seed
    with torch.random.fork_rng(devices=[]):  # the head's initialisation, seeded, leaving global state alone
        torch.manual_seed(seed)
        model = FrozenEncoderClassifier(encoder, len(data.classes))
    size = int(getattr(encoder, "image_size", data.train.images.shape[1]))
    return fit_classifier(model, list(model.head.parameters()), data, size, cfg, desc, progress, seed)


def mean_over_trials(run: Callable[[int], ProbeResult], cfg: ProbeConfig) -> tuple[ProbeResult, list[ProbeResult]]:
    """Run ``cfg.trials`` seeds and average top-1/top-5 as the paper does (Table 2: 3 trials); the
    confusion matrix and per-class accuracy are those of the first trial."""
    results = [run(cfg.seed + t) for t in range(cfg.trials)]
    first = copy.deepcopy(results[0])
    first.top1 = float(np.mean([r.top1 for r in results]))
    first.top5 = float(np.mean([r.top5 for r in results]))
    return first, results
