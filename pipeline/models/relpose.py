"""The relative-pose network: a strip encoder that respects the panorama's wrap-around, and three fusions of A and B.

Every fusion predicts three distributions over bins, so they share one loss and one read-out:

- **bearing** of B from A: one logit per column of A's strip (:func:`pipeline.relpose.geometry.angle_to_column`);
- **yaw** of B relative to A: one logit per circular shift of B's strip against A's;
- **distance**: logits over ``distance_bins`` equal bins of [0, ``max_distance``] metres.

Fusions (``fusion``):

- ``late`` (the paper's): each view pooled to one vector (mean and max over its columns), the 4 views' vectors
  of A and of B concatenated in view order, an MLP;
- ``mid``: the two strips' per-column features side by side, column by column, then a circular 1-D conv trunk;
- ``correlation``: a cost volume. The circular cross-correlation of the two strips' unit column features over
  every shift gives the yaw logits; B's features, softly rotated by that yaw, are correlated with A's at a few
  local shifts per column (parallax: how far each direction moved between A and B), and a circular 1-D conv trunk
  turns that into bearing logits per column and, pooled, distance logits. Rotating A shifts its bearing logits
  with it and rotating B changes only the yaw logits (exactly, for shifts by whole feature columns).

The encoder pads circularly along the strip's width, so a rotation of the agent by whole feature columns (8
pixels) is exactly a circular shift of its features. It uses GroupNorm, never batch statistics, so a pair's
prediction does not depend on the rest of the batch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from pipeline.models.recorded import records_kwargs

FUSIONS = ("late", "mid", "correlation")
STRIDE = 8  # strip pixels per feature column


@dataclass
class RelPoseLogits:
    """Logits of one batch of pairs: bearing (P, N), yaw (P, N), distance (P, K)."""

    bearing: torch.Tensor
    yaw: torch.Tensor
    distance: torch.Tensor


@dataclass
class Prepared:
    """Encoded strips and what the fusion derives from each strip alone (:meth:`RelPoseNet.prepare`)."""

    features: torch.Tensor  # (B, dim, N) column features
    unit: torch.Tensor | None = None  # (B, dim, N) centred unit columns (correlation fusion)
    spectrum: torch.Tensor | None = None  # (B, dim, N // 2 + 1) their FFT along the strip
    projection: torch.Tensor | None = None  # (B, 8, N) their projection

    def take(self, index: torch.Tensor) -> Prepared:
        """The strips at ``index`` (repeats allowed): one row per pair."""
        fields = (getattr(self, f.name) for f in dataclasses.fields(self))
        return Prepared(*(None if t is None else t[index] for t in fields))


class CircularConv2d(nn.Conv2d):
    """A conv whose padding wraps around along the width (the strip's angle) and is zero along the height."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int = 1):
        super().__init__(cin, cout, kernel, stride=stride, padding=(kernel // 2, 0))  # zeros along the height
        self.pad = kernel // 2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(F.pad(x, (self.pad, self.pad, 0, 0), mode="circular"))


class CircularConv1d(nn.Conv1d):
    """A 1-D conv over strip columns, padded circularly."""

    def __init__(self, cin: int, cout: int, kernel: int):
        super().__init__(cin, cout, kernel, padding=kernel // 2, padding_mode="circular")


def _block(cin: int, cout: int, kernel: int, stride: int) -> nn.Sequential:
    return nn.Sequential(CircularConv2d(cin, cout, kernel, stride), nn.GroupNorm(8, cout), nn.ReLU(inplace=True))


class StripEncoder(nn.Module):
    """(B, H, 4H, 3) uint8 strips -> (B, dim, 4H / 8) per-column features (height folded into channels, so a
    column keeps where along it things are: the floor's edge is what tells distance)."""

    def __init__(self, image_size: int = 64, dim: int = 64, width: int = 32):
        super().__init__()
        self.convs = nn.Sequential(
            _block(3, width, 5, 2),
            _block(width, 2 * width, 3, 2),
            _block(2 * width, 2 * width, 3, 2),
            _block(2 * width, width, 3, 1),
        )
        rows = image_size // STRIDE
        self.columns = nn.Conv1d(width * rows, dim, 1)

    def forward(self, strips: torch.Tensor) -> torch.Tensor:
        return self.column_features(strips.permute(0, 3, 1, 2).float().div_(255.0))

    def column_features(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) float images in [0, 1] -> (B, dim, W / 8)."""
        return self.top(self.trunk(images))

    def trunk(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) float images in [0, 1] -> (B, 2 * width, rows, N): every conv block but the last."""
        return self.convs[:-1](images - 0.5)

    def top(self, trunk: torch.Tensor) -> torch.Tensor:
        """The trunk's output -> (B, dim, N): the last conv block and the column map, the part an agent can tune
        (:class:`pipeline.models.relpose_agent.TunedTop`)."""
        return encoder_top(self.convs[-1], self.columns, trunk)


def encoder_top(block: nn.Module, columns: nn.Conv1d, trunk: torch.Tensor) -> torch.Tensor:
    """A strip encoder's last conv block then its column map (height folded into channels) on trunk features."""
    x = block(trunk)  # (B, width, rows, N)
    b, c, h, n = x.shape
    return columns(x.reshape(b, c * h, n))


class RelPoseViewEncoder(StripEncoder):
    """The strip encoder read as a single-image encoder, for the room-type probes: (B, 3, H, W) float images in
    [0, 1] -> (B, 2 * dim), each column feature's mean and max over the image. Its weights are a RelPoseNet's
    ``encoder.*``; a single view wraps around at its edges where a strip would continue."""

    def __init__(self, image_size: int = 64, dim: int = 64, width: int = 32):
        super().__init__(image_size, dim, width)
        self.image_size, self.feature_dim = image_size, 2 * dim

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        f = self.column_features(images)
        return torch.cat([f.mean(-1), f.amax(-1)], dim=1)


def _view_vectors(f: torch.Tensor) -> torch.Tensor:
    """(P, dim, N) column features -> (P, 8 * dim): each view's mean and max over its columns, in strip order."""
    views = f.reshape(*f.shape[:2], 4, f.shape[-1] // 4)
    return torch.cat([views.mean(-1), views.amax(-1)], dim=1).flatten(1)


def _unit_columns(f: torch.Tensor) -> torch.Tensor:
    """Each column's deviation from its strip's mean column, scaled to unit length: what the columns of one strip
    share (the light, the room's colour) says nothing about which column matches which, and without the
    centring every column's feature collapses onto that shared direction (cosines of 0.99 everywhere)."""
    return F.normalize(f - f.mean(-1, keepdim=True), dim=1)


def circular_xcorr(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``out[..., s] = sum_c sum_n a[..., c, n] * b[..., c, (n + s) % N]``, by FFT: (..., C, N) x2 -> (..., N)."""
    n = a.shape[-1]
    spectrum = (torch.fft.rfft(a, dim=-1).conj() * torch.fft.rfft(b, dim=-1)).sum(dim=-2)
    return torch.fft.irfft(spectrum, n=n, dim=-1)


def circular_align(b: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``out[..., c, n] = sum_s weights[..., s] * b[..., c, (n + s) % N]``: B rotated by a distribution of shifts."""
    n = b.shape[-1]
    spectrum = torch.fft.rfft(weights, dim=-1).conj().unsqueeze(-2) * torch.fft.rfft(b, dim=-1)
    return torch.fft.irfft(spectrum, n=n, dim=-1)


class RelPoseNet(nn.Module):
    """Encodes strips once (:meth:`encode`), then scores any pairs of encoded strips (:meth:`pair_logits`)."""

    @records_kwargs
    def __init__(
        self,
        fusion: str = "correlation",
        image_size: int = 64,
        dim: int = 64,
        width: int = 32,
        hidden: int = 48,
        local_shifts: int = 3,
        distance_bins: int = 32,
        max_distance: float = 5.0,
    ):
        super().__init__()
        if fusion not in FUSIONS:
            raise ValueError(f"fusion={fusion!r}: use one of {list(FUSIONS)}")
        self.fusion, self.max_distance, self.local_shifts = fusion, max_distance, local_shifts
        self.columns = 4 * image_size // STRIDE
        self.encoder = StripEncoder(image_size, dim, width)
        n, k = self.columns, distance_bins
        if fusion == "late":
            self.mlp = nn.Sequential(nn.Linear(16 * dim, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU())
            self.bearing_out, self.yaw_out, self.distance_out = nn.Linear(256, n), nn.Linear(256, n), nn.Linear(256, k)
            return
        if fusion == "mid":
            trunk_in = 2 * dim
            self.yaw_out = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, n))
        else:
            trunk_in = 2 * local_shifts + 1 + 16
            self.project = nn.Conv1d(dim, 8, 1)  # A's and aligned B's own appearance, 8 channels each
            self.yaw_scale = nn.Parameter(torch.tensor(10.0))
            self.yaw_refine = CircularConv1d(1, 1, 5)
            with torch.no_grad():  # start as the identity: the yaw is the correlation's peak until it learns more
                self.yaw_refine.weight.zero_()
                self.yaw_refine.weight[0, 0, 2] = 1.0
                self.yaw_refine.bias.zero_()
        self.trunk = nn.Sequential(
            CircularConv1d(trunk_in, hidden, 5),
            nn.ReLU(),
            CircularConv1d(hidden, hidden, 5),
            nn.ReLU(),
            CircularConv1d(hidden, hidden, 5),
            nn.ReLU(),
        )
        self.bearing_out = nn.Conv1d(hidden, 1, 1)
        self.distance_out = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, k))

    @property
    def distance_bins(self) -> int:
        return self.distance_out.out_features if self.fusion == "late" else self.distance_out[-1].out_features

    def encode(self, strips: torch.Tensor) -> torch.Tensor:
        """(B, H, 4H, 3) uint8 -> (B, dim, N)."""
        return self.encoder(strips)

    def prepare(self, features: torch.Tensor) -> Prepared:
        """What every pair a strip is in shares, computed once per strip: its column features and, for
        correlation fusion, its centred unit columns, their spectrum along the strip, and their projection."""
        if self.fusion != "correlation":
            return Prepared(features)
        unit = _unit_columns(features)
        return Prepared(features, unit, torch.fft.rfft(unit, dim=-1), self.project(unit))

    def pair_logits(self, fa: torch.Tensor, fb: torch.Tensor) -> RelPoseLogits:
        """Logits for pairs (A, B) of encoded strips, (P, dim, N) each."""
        return self.score(self.prepare(fa), self.prepare(fb))

    def indexed_pair_logits(self, features: torch.Tensor, i: torch.Tensor, j: torch.Tensor) -> RelPoseLogits:
        """Logits for the pairs (features[i], features[j]) of B encoded strips: each strip prepared once, however
        many pairs it is in (the all-pairs batch scores up to B^2 pairs of B strips)."""
        prepared = self.prepare(features)
        return self.score(prepared.take(i), prepared.take(j))

    def score(self, a: Prepared, b: Prepared) -> RelPoseLogits:
        """Logits for pairs of prepared strips, one pair per row."""
        if self.fusion == "late":
            h = self.mlp(torch.cat([_view_vectors(a.features), _view_vectors(b.features)], dim=1))
            return RelPoseLogits(self.bearing_out(h), self.yaw_out(h), self.distance_out(h))
        if self.fusion == "mid":
            h = self.trunk(torch.cat([a.features, b.features], dim=1))
            pooled = torch.cat([h.mean(-1), h.amax(-1)], dim=1)
            return RelPoseLogits(self.bearing_out(h).squeeze(1), self.yaw_out(pooled), self.distance_out(pooled))
        n = a.unit.shape[-1]
        # circular_xcorr(a.unit, b.unit) / n and circular_align(b, .), from the strips' own spectra
        scores = torch.fft.irfft((a.spectrum.conj() * b.spectrum).sum(dim=-2), n=n, dim=-1) / n
        yaw = self.yaw_refine((scores * self.yaw_scale).unsqueeze(1)).squeeze(1)
        turn = torch.fft.rfft(torch.softmax(yaw, dim=-1), dim=-1).conj().unsqueeze(-2)
        aligned = torch.fft.irfft(turn * b.spectrum, n=n, dim=-1)
        # The projection is per column and the turn's weights sum to 1, so turning B's projection is
        # projecting the turned B: 8 channels turned instead of dim.
        aligned_projection = torch.fft.irfft(turn * torch.fft.rfft(b.projection, dim=-1), n=n, dim=-1)
        local = [
            (a.unit * torch.roll(aligned, -d, dims=-1)).sum(1) for d in range(-self.local_shifts, self.local_shifts + 1)
        ]
        h = self.trunk(torch.cat([torch.stack(local, dim=1), a.projection, aligned_projection], dim=1))
        pooled = torch.cat([h.mean(-1), h.amax(-1)], dim=1)
        return RelPoseLogits(self.bearing_out(h).squeeze(1), yaw, self.distance_out(pooled))

    def forward(self, strips_a: torch.Tensor, strips_b: torch.Tensor) -> RelPoseLogits:
        return self.pair_logits(self.encode(strips_a), self.encode(strips_b))
