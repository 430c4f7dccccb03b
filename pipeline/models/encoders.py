"""Visual encoders: one RGB frame (N, 3, H, W) in, one average-pooled d-dim feature vector out.

The paper (section 4.1, 5.1) encodes every RGB frame of a panorama with a half-width ResNet18 and
average-pools the final feature map, so each frame gives V_t[i] in R^d. That ResNet is ~17x slower than a
Nature-CNN-like net on our CPUs (docs/ARCHITECTURE.md section 6), so the small CNN is the CPU default and the ResNet is
for GPU runs. Both normalise with GroupNorm or nothing, never BatchNorm: a sample's features must not depend
on what else is in the batch, or the learner could not reproduce the actor's log-probs (docs/ARCHITECTURE.md section 5).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import nn

from pipeline.config import ConfigError

SUPPORTED_IMAGE_SIZES = (64, 128)


def layer_init(layer: nn.Module, std: float = math.sqrt(2), bias_const: float = 0.0) -> nn.Module:
    """Orthogonal weights, constant bias: CleanRL's initialisation for every conv and linear layer."""
    nn.init.orthogonal_(layer.weight, std)
    if layer.bias is not None:
        nn.init.constant_(layer.bias, bias_const)
    return layer


def recurrent_init(rnn: nn.Module) -> nn.Module:
    """Orthogonal weights, zero biases for a GRU or LSTM: CleanRL's recurrent initialisation."""
    for name, param in rnn.named_parameters():
        if "weight" in name:
            nn.init.orthogonal_(param, 1.0)
        else:
            nn.init.constant_(param, 0.0)
    return rnn


def to_float_image(images: torch.Tensor) -> torch.Tensor:
    """uint8 in [0, 255] -> float in [0, 1]; float input is taken to be in [0, 1] already (augmented)."""
    if images.dtype == torch.uint8:
        return images.float() / 255.0
    return images.float()


def _check_images(images: torch.Tensor, name: str) -> None:
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValueError(f"{name} expects images of shape (N, 3, H, W), got {tuple(images.shape)}")


class Encoder(nn.Module):
    """What both encoders share: ``compute_dtype``, the dtype their convolutions run in. None (the default, and
    what every actor uses) is float32; the learner's ``precision: bf16`` sets torch.bfloat16, which runs the
    convolutions under autocast (AMX or AVX-512 BF16 on recent CPUs, tensor cores on GPUs) and hands float32
    features on. It is a run setting, not a weight: checkpoints do not store it."""

    compute_dtype: torch.dtype | None = None

    def _convolve(self, convs: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        if self.compute_dtype is None:
            return convs(x)
        with torch.autocast(x.device.type, dtype=self.compute_dtype):
            return convs(x).float()


class BasicBlock(nn.Module):
    """ResNet basic block (He et al. 2016) with GroupNorm, as in habitat's ResNet (Wijmans et al. 2019)."""

    expansion = 1

    def __init__(self, in_planes: int, planes: int, ngroups: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_planes, planes, kernel_size=3, stride=stride, padding=1, bias=False)
        self.norm1 = nn.GroupNorm(ngroups, planes)
        self.conv2 = nn.Conv2d(planes, planes, kernel_size=3, stride=1, padding=1, bias=False)
        self.norm2 = nn.GroupNorm(ngroups, planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample: nn.Module = nn.Identity()
        if stride != 1 or in_planes != planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_planes, planes, kernel_size=1, stride=stride, bias=False),
                nn.GroupNorm(ngroups, planes),
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.norm1(self.conv1(x)))
        out = self.norm2(self.conv2(out))
        return self.relu(out + self.downsample(x))


class ResNet18Half(Encoder):
    """Half-width ResNet18 (channels 32-64-128-256), the paper's encoder (section 5.1), average-pooled to
    d=256.

    GroupNorm with base_planes // 2 groups follows habitat's ResNet (Wijmans et al. 2019), which the paper's
    agent is built on (section 4.1).
    """

    def __init__(self, image_size: int = 64, base_planes: int = 32, blocks: tuple[int, ...] = (2, 2, 2, 2)) -> None:
        super().__init__()
        ngroups = base_planes // 2
        self.image_size = image_size
        self.stem = nn.Sequential(
            nn.Conv2d(3, base_planes, kernel_size=7, stride=2, padding=3, bias=False),
            nn.GroupNorm(ngroups, base_planes),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=3, stride=2, padding=1),
        )
        layers: list[nn.Module] = []
        in_planes = base_planes
        for i, num_blocks in enumerate(blocks):
            planes = base_planes * 2**i
            for b in range(num_blocks):
                stride = 2 if (i > 0 and b == 0) else 1
                layers.append(BasicBlock(in_planes, planes, ngroups, stride))
                in_planes = planes
        self.layers = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.feature_dim = in_planes
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")

    def feature_maps(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) -> the last feature map (N, d, h, w), before pooling (mid-level goal fusion reads it)."""
        _check_images(images, "ResNet18Half")
        return self._convolve(lambda x: self.layers(self.stem(x)), to_float_image(images))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.pool(self.feature_maps(images)).flatten(1)


class SmallCNN(Encoder):
    """Nature-CNN-like encoder (Mnih et al. 2015 conv stack), the CPU default; we average-pool its last
    feature map instead of flattening it so that its output means what the paper's V_t means (section 4.1)."""

    def __init__(self, image_size: int = 64, feature_dim: int = 128) -> None:
        super().__init__()
        self.image_size = image_size
        self.feature_dim = feature_dim
        self.convs = nn.Sequential(
            layer_init(nn.Conv2d(3, 32, kernel_size=8, stride=4)),
            nn.ReLU(inplace=True),
            layer_init(nn.Conv2d(32, 64, kernel_size=4, stride=2)),
            nn.ReLU(inplace=True),
            layer_init(nn.Conv2d(64, feature_dim, kernel_size=3, stride=1)),
            nn.ReLU(inplace=True),
        )
        self.pool = nn.AdaptiveAvgPool2d(1)

    def feature_maps(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) -> the last feature map (N, d, h, w), before pooling (mid-level goal fusion reads it)."""
        _check_images(images, "SmallCNN")
        return self._convolve(self.convs, to_float_image(images) - 0.5)  # centred: there is no norm layer to do it

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.pool(self.feature_maps(images)).flatten(1)


def _relpose_view_encoder(**kwargs: int) -> Encoder:
    from pipeline.models.relpose import RelPoseViewEncoder

    return RelPoseViewEncoder(**kwargs)


# relpose_strip: the relative-pose network's strip encoder, read one view at a time (probes only)
ENCODERS: dict[str, Callable[..., Encoder]] = {
    "resnet18_half": ResNet18Half,
    "small_cnn": SmallCNN,
    "relpose_strip": _relpose_view_encoder,
}


def build_encoder(name: str, image_size: int = 64, **kwargs: int) -> Encoder:
    """Encoder by name, so a checkpoint that records ``encoder=name`` can be rebuilt (probes, resume, actors).

    The returned module has ``feature_dim`` (d) and ``image_size`` attributes.
    """
    if name not in ENCODERS:
        raise ConfigError(f"encoder={name!r} is not known; use one of {sorted(ENCODERS)}")
    if image_size not in SUPPORTED_IMAGE_SIZES:
        raise ConfigError(
            f"image_size={image_size} is not supported by the encoders; use one of {list(SUPPORTED_IMAGE_SIZES)}"
        )
    return ENCODERS[name](image_size=image_size, **kwargs)
