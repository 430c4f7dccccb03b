"""Image augmentation with parameters drawn from an episode's augmentation seed, batched with kornia ops.

Weak augmentation for RL (section 4.3, appendix B): RandomResizedCrop scale (0.8, 1.0) + ColorJitter 0.2 (all
four). Strong augmentation for SSL (section 4.4, appendix C): RandomResizedCrop scale (0.2, 1.0), ColorJitter
0.4 (all four) with p=0.8, grayscale p=0.2, Gaussian blur kernel 11 sigma (0.1, 2.0) p=0.5, horizontal flip
p=0.5, in MoCo v2's order (Chen et al. 2020b). Both follow torchvision's formulas (kornia's
torchvision-compatible ``enhance`` ops).

Modes (section 4.3, Table 1 "Data Aug."):
- "episodic": one draw per episode (per view), the same at every step of the episode;
- "inconsistent": a new draw per frame (the paper's baseline, after Mezghani et al. 2021);
- "none": no augmentation, only the uint8 -> float conversion.

Reproducibility (docs/ARCHITECTURE.md section 5): every draw comes from a ``torch.Generator`` seeded by mixing the
episode's stored integer augmentation seed with a stream number (0 for the episodic draw, t + 1 for frame t, a
fixed constant for the goal), with SplitMix64, never Python's ``hash()`` and never kornia's or torch's global
RNG. So an actor that asks for ``params_for_step(seed, t)`` and a learner that asks for
``params_for_episode(seed, T)`` get the same numbers, and :meth:`ImageAugment.apply` treats each image on its
own, so the same parameters give the same pixels whether an image is augmented alone or inside a (B, T, V)
batch. :meth:`ImageAugment.augment_one` is the plain per-image reference that the batched path is tested to
agree with (tests/test_augment.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Literal

import torch
from kornia.color import rgb_to_grayscale
from kornia.enhance import (
    adjust_brightness_accumulative,
    adjust_contrast_with_mean_subtraction,
    adjust_saturation_with_gray_subtraction,
)
from kornia.filters import gaussian_blur2d
from torch.nn import functional as F

from pipeline.algos.configs import AUG_MODES
from pipeline.config import ConfigError
from pipeline.models.encoders import to_float_image
from pipeline.threads import fine_grained_ops

AugMode = Literal["episodic", "inconsistent", "none"]
PIXEL_CHUNK = 32  # images per chunk of pixel ops: ~1.5 MB at 64 px, stays in L2/L3 cache
RRC_TRIES = 10  # torchvision's RandomResizedCrop tries 10 times before falling back to a centre crop
# Uniforms per draw, in column order: crop area and ratio per try, crop position (top, left), colour factors,
# colour order, coins (jitter, grayscale, blur, flip), blur sigma.
UNIFORM_COLUMNS = (RRC_TRIES, RRC_TRIES, 2, 4, 4, 4, 1)
RECENT_DRAWS = 1024  # per-frame draws an augmentation keeps for the steps that ask for them again
GOAL_STREAM = 1 << 62  # stream of the goal panorama's draw; frame streams are t + 1, far below this
_MASK64 = (1 << 64) - 1


def _splitmix64(x: int) -> int:
    """One SplitMix64 step (Steele et al. 2014): a fixed integer mix, the same on every machine and run."""
    x = (x + 0x9E3779B97F4A7C15) & _MASK64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK64
    return x ^ (x >> 31)


def stream_seed(aug_seed: int, stream: int) -> int:
    """Seed for draw ``stream`` of the episode with augmentation seed ``aug_seed`` (64-bit unsigned)."""
    return _splitmix64(_splitmix64(int(aug_seed) & _MASK64) ^ (int(stream) & _MASK64))


def crop_boxes(
    u_area: torch.Tensor,
    u_ratio: torch.Tensor,
    u_top: torch.Tensor,
    u_left: torch.Tensor,
    height: int,
    width: int,
    scale: tuple[float, float],
    ratio: tuple[float, float],
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """torchvision's ``RandomResizedCrop.get_params`` for n images at once, from float64 uniforms in [0, 1):
    ``u_area`` and ``u_ratio`` (n, tries) give each try's area and log aspect ratio; ``u_top`` and ``u_left`` the
    box position, (n,) or (n, tries) with the winning try's used. The first try whose box fits wins; if none
    does, torchvision's fallback: a centre crop, the aspect ratio clamped to ``ratio`` (the whole image for a
    square input when the range holds 1). Returns (top, left, h, w), each (n,) long. The one RandomResizedCrop:
    the RL/SSL augmentation here and the probes' (``probes.linear.RandomResizedCropFlip``) both draw with it."""
    n = u_area.shape[0]
    s0, s1 = scale
    log_r0, log_r1 = math.log(ratio[0]), math.log(ratio[1])
    target_area = float(height * width) * (s0 + (s1 - s0) * u_area)
    aspect = torch.exp(log_r0 + (log_r1 - log_r0) * u_ratio)
    w = torch.round(torch.sqrt(target_area * aspect)).long()
    h = torch.round(torch.sqrt(target_area / aspect)).long()
    ok = (w > 0) & (w <= width) & (h > 0) & (h <= height)
    first = ok.long().argmax(dim=1, keepdim=True)  # index of the first valid try (0 if none is valid)
    any_ok = ok.any(dim=1)
    if u_top.ndim == 2:
        u_top, u_left = u_top.gather(1, first).squeeze(1), u_left.gather(1, first).squeeze(1)
    # torchvision's fallback box, from the ratio range as exp(log(.)) (what the tries sample from)
    lo, hi = math.exp(log_r0), math.exp(log_r1)
    in_ratio = width / height
    fw, fh = (
        (width, round(width / lo))
        if in_ratio < lo
        else (round(height * hi), height)
        if in_ratio > hi
        else (width, height)
    )
    w = torch.where(any_ok, w.gather(1, first).squeeze(1), torch.full((n,), fw))
    h = torch.where(any_ok, h.gather(1, first).squeeze(1), torch.full((n,), fh))
    top = torch.floor(u_top * (height - h + 1).double()).long().clamp(max=height - h)
    left = torch.floor(u_left * (width - w + 1).double()).long().clamp(max=width - w)
    top = torch.where(any_ok, top, torch.full((n,), (height - fh) // 2))
    left = torch.where(any_ok, left, torch.full((n,), (width - fw) // 2))
    return top, left, h, w


def make_generator(seed: int) -> torch.Generator:
    """A CPU generator with this seed; parameters are always drawn on the CPU so they match across devices."""
    generator = torch.Generator(device="cpu")
    generator.manual_seed(seed)
    return generator


@dataclass(frozen=True)
class AugParams:
    """Parameters of a set of draws; every field has the same leading ``shape`` (one entry per draw).

    ``crop`` is (top, left, height, width) in input pixels; ``factors`` is (brightness, contrast, saturation,
    hue) with hue in turns as torchvision's; ``order`` is the permutation in which the four colour ops run.
    """

    crop: torch.Tensor  # (*shape, 4) long
    jitter: torch.Tensor  # (*shape,) bool: colour jitter applied
    factors: torch.Tensor  # (*shape, 4) float32
    order: torch.Tensor  # (*shape, 4) long
    gray: torch.Tensor  # (*shape,) bool
    blur: torch.Tensor  # (*shape,) bool
    sigma: torch.Tensor  # (*shape,) float32
    flip: torch.Tensor  # (*shape,) bool

    @property
    def shape(self) -> torch.Size:
        return self.jitter.shape

    def __getitem__(self, index: int | slice | tuple | torch.Tensor) -> AugParams:
        """Index the leading (draw) dims, e.g. ``params[t]`` is frame t's draws."""
        return AugParams(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    def reshape(self, *shape: int) -> AugParams:
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            trailing = value.shape[len(self.shape) :]
            out[f.name] = value.reshape(*shape, *trailing)
        return AugParams(**out)

    def unsqueeze(self, dim: int) -> AugParams:
        """Add a leading size-1 dim (``dim`` counts leading dims only, >= 0)."""
        return self.reshape(*self.shape[:dim], 1, *self.shape[dim:])

    @staticmethod
    def stack(params: Sequence[AugParams], dim: int = 0) -> AugParams:
        return AugParams(**{f.name: torch.stack([getattr(p, f.name) for p in params], dim) for f in fields(AugParams)})

    def equal(self, other: AugParams) -> bool:
        return all(torch.equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))


class ImageAugment:
    """Random resized crop, colour jitter, grayscale, blur and flip with reproducible per-sample parameters.

    Use :class:`WeakAugment` or :class:`StrongAugment` for the paper's two sets; this base holds the
    mechanics. Images are (*lead, 3, H, W) uint8 or float in [0, 1], with H = W = ``image_size``; output is
    float in [0, 1].
    """

    def __init__(
        self,
        mode: AugMode = "episodic",
        image_size: int = 64,
        num_views: int = 4,
        crop_scale: tuple[float, float] = (0.8, 1.0),
        crop_ratio: tuple[float, float] = (3.0 / 4.0, 4.0 / 3.0),
        brightness: float = 0.2,
        contrast: float = 0.2,
        saturation: float = 0.2,
        hue: float = 0.2,
        jitter_p: float = 1.0,
        gray_p: float = 0.0,
        blur_p: float = 0.0,
        blur_kernel: int = 11,
        blur_sigma: tuple[float, float] = (0.1, 2.0),
        flip_p: float = 0.0,
    ) -> None:
        if mode not in AUG_MODES:
            raise ConfigError(f"augment mode={mode!r} is not known; use one of {list(AUG_MODES)}")
        if not 0.0 < crop_scale[0] <= crop_scale[1] <= 1.0:
            raise ConfigError(f"augment crop_scale={crop_scale} must satisfy 0 < low <= high <= 1")
        if not 0.0 <= hue <= 0.5:
            raise ConfigError(f"augment hue={hue} must be in [0, 0.5] (turns, as torchvision's ColorJitter)")
        if blur_kernel % 2 != 1 or blur_kernel // 2 >= image_size:
            raise ConfigError(f"augment blur_kernel={blur_kernel} must be odd and smaller than the image")
        for name, p in (("jitter_p", jitter_p), ("gray_p", gray_p), ("blur_p", blur_p), ("flip_p", flip_p)):
            if not 0.0 <= p <= 1.0:
                raise ConfigError(f"augment {name}={p} must be a probability in [0, 1]")
        self.mode: AugMode = mode
        self.image_size = image_size
        self.num_views = num_views
        self.crop_scale = crop_scale
        self.crop_ratio = crop_ratio
        self.strengths = (brightness, contrast, saturation, hue)
        self.jitter_p = jitter_p
        self.gray_p = gray_p
        self.blur_p = blur_p
        self.blur_kernel = blur_kernel
        self.blur_sigma = blur_sigma
        self.flip_p = flip_p
        self._recent: dict[tuple[int, int], AugParams] = {}  # (seed, stream) -> draws; see params_for_step

    # ------------------------------------------------------------------------------------------ drawing
    def sample(self, shape: Sequence[int], generator: torch.Generator) -> AugParams:
        """Draw parameters for ``shape`` independent images. All uniforms come from one generator call, and
        every field is drawn every time, so a generator's stream does not depend on the probabilities."""
        shape = tuple(shape)
        u = torch.rand(math.prod(shape), sum(UNIFORM_COLUMNS), generator=generator, dtype=torch.float64)
        return self.from_uniforms(u).reshape(*shape)

    def from_uniforms(self, u: torch.Tensor) -> AugParams:
        """Parameters of N draws from their (N, sum(UNIFORM_COLUMNS)) uniforms. Row-wise, so the draws of many
        frames can be turned into parameters in one batch with the same result as one by one."""
        u_area, u_ratio, u_pos, u_factors, u_order, u_coins, u_sigma = torch.split(u, UNIFORM_COLUMNS, dim=1)
        top, left, height, width = self._crop_boxes(u_area, u_ratio, u_pos)
        b, c, s, h = self.strengths
        low = torch.tensor([max(0.0, 1.0 - b), max(0.0, 1.0 - c), max(0.0, 1.0 - s), -h], dtype=torch.float64)
        high = torch.tensor([1.0 + b, 1.0 + c, 1.0 + s, h], dtype=torch.float64)
        s0, s1 = self.blur_sigma
        params = AugParams(
            crop=torch.stack([top, left, height, width], dim=1),
            jitter=u_coins[:, 0] < self.jitter_p,
            factors=(low + (high - low) * u_factors).float(),
            order=torch.argsort(u_order, dim=1),  # a uniform random permutation of the 4 colour ops
            gray=u_coins[:, 1] < self.gray_p,
            blur=u_coins[:, 2] < self.blur_p,
            sigma=(s0 + (s1 - s0) * u_sigma[:, 0]).float(),
            flip=u_coins[:, 3] < self.flip_p,
        )
        return params

    def _crop_boxes(self, u_area: torch.Tensor, u_ratio: torch.Tensor, u_pos: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """:func:`crop_boxes` on the square image: RRC_TRIES tries per image, one position per image."""
        size = self.image_size
        return crop_boxes(u_area, u_ratio, u_pos[:, 0], u_pos[:, 1], size, size, self.crop_scale, self.crop_ratio)

    def params_for_step(self, aug_seed: int, step: int) -> AugParams | None:
        """Draws (V,) for frame ``step`` of an episode: what an actor applies. None when mode is "none"."""
        if self.mode == "none":
            return None
        # An actor asks for every step of its episode, and in episodic mode they are all stream 0's draw: keep
        # the recent draws rather than seed a generator and redo RandomResizedCrop's tries each step.
        key = (int(aug_seed), self._stream(step))
        params = self._recent.get(key)
        if params is None:
            params = self.from_uniforms(self._step_uniforms(aug_seed, step))
            if len(self._recent) >= RECENT_DRAWS:
                del self._recent[next(iter(self._recent))]  # the oldest
            self._recent[key] = params
        return params

    def _stream(self, step: int) -> int:
        """The draw stream of frame ``step``: 0 for every frame when episodic, t + 1 otherwise."""
        return 0 if self.mode == "episodic" else step + 1

    def _step_uniforms(self, aug_seed: int, step: int) -> torch.Tensor:
        """(V, columns) uniforms of frame ``step`` (its stream: :meth:`_stream`)."""
        generator = make_generator(stream_seed(aug_seed, self._stream(step)))
        return torch.rand(self.num_views, sum(UNIFORM_COLUMNS), generator=generator, dtype=torch.float64)

    def params_for_episode(self, aug_seed: int, num_frames: int | None = None) -> AugParams | None:
        """Draws for a whole episode, what a learner applies to its (T, V, 3, H, W) frames.

        episodic: shape (1, V), which broadcasts over any T (``num_frames`` may be None), so all T frames of a
        view share one crop and run as one batch; inconsistent: shape (T, V), row t equal to
        ``params_for_step(seed, t)`` (``num_frames`` is required); None for mode "none".
        """
        if self.mode == "none":
            return None
        if self.mode == "episodic":
            return self.params_for_step(aug_seed, 0).unsqueeze(0)
        if num_frames is None:
            raise ValueError("params_for_episode: inconsistent augmentation needs num_frames (one draw per frame)")
        # One generator per frame (so an actor can draw frame t alone), one vectorised transform for all frames.
        u = torch.cat([self._step_uniforms(aug_seed, t) for t in range(num_frames)])
        return self.from_uniforms(u).reshape(num_frames, self.num_views)

    def params_for_goal(self, aug_seed: int) -> AugParams | None:
        """Draws (V,) for the episode's goal panorama, which is encoded once per episode in every mode."""
        if self.mode == "none":
            return None
        return self.sample((self.num_views,), make_generator(stream_seed(aug_seed, GOAL_STREAM)))

    def params_for_steps(self, aug_seeds: Sequence[int], steps: Sequence[int]) -> AugParams | None:
        """Draws (N, V) for N actors, each at its own episode's seed and step."""
        if self.mode == "none":
            return None
        return AugParams.stack([self.params_for_step(s, t) for s, t in zip(aug_seeds, steps, strict=True)])

    def params_for_episodes(self, aug_seeds: Sequence[int], num_frames: int | None = None) -> AugParams | None:
        """Draws for a padded batch of B episodes: (B, 1, V) episodic or (B, T, V) inconsistent."""
        if self.mode == "none":
            return None
        return AugParams.stack([self.params_for_episode(s, num_frames) for s in aug_seeds])

    # ----------------------------------------------------------------------------------------- applying
    def apply(self, images: torch.Tensor, params: AugParams | None, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Augment images (*lead, 3, H, W) with params whose shape broadcasts to ``lead`` (e.g. (B, 1, V)
        against (B, T, V)). Each image is processed on its own, so results do not depend on the batch around
        it. ``mask`` (a leading part of ``lead``, e.g. (B, T)) skips padded frames; they come back as zeros.

        What each image gets is :meth:`augment_one` with its own draw; this path only batches it. Images go
        through in cache-sized chunks, each from its uint8 (or float) input to its place in the one output
        tensor: chained elementwise passes over a whole (B*T*V) batch would stream every pass through memory,
        and each full-size intermediate would be a fresh allocation (page faults cost as much as the pass on
        these machines). Images that run the colour ops in the same order go side by side, so most chunks run
        each op once on the whole chunk rather than on gathered subsets (episodic draws cover many frames)."""
        with fine_grained_ops():  # the ops below are chunk-sized (pipeline/threads.py)
            return self._apply(images, params, mask)

    def _apply(self, images: torch.Tensor, params: AugParams | None, mask: torch.Tensor | None) -> torch.Tensor:
        """:meth:`apply`, inside :func:`fine_grained_ops` (one intra-op thread where idle threads sleep)."""
        if params is None:
            x = to_float_image(images)
            return x if mask is None else x * _expand_mask(mask, x.shape[:-3]).to(x.dtype)[..., None, None, None]
        lead = tuple(images.shape[:-3])
        if images.shape[-3:] != (3, self.image_size, self.image_size):
            raise ValueError(
                f"augment expects (*, 3, {self.image_size}, {self.image_size}) images, got {tuple(images.shape)}; "
                "set image_size to the stored frame size"
            )
        try:
            broadcast = torch.broadcast_shapes(tuple(params.shape), lead)
        except RuntimeError:
            broadcast = None
        if broadcast != lead:
            raise ValueError(f"augment params of shape {tuple(params.shape)} do not broadcast to images {lead}")
        num_draws = math.prod(params.shape)
        # draw[i] = which draw image i uses; a draw shared by many frames (episodic) is one group.
        draw = torch.arange(num_draws).reshape(params.shape).expand(lead).reshape(-1)
        flat = params.reshape(num_draws)
        images = images.reshape(-1, *images.shape[-3:])
        real = torch.arange(len(images)) if mask is None else _expand_mask(mask, lead).reshape(-1).cpu().nonzero()[:, 0]
        grouping, group_sizes = self._jitter_groups(flat[draw[real]])
        order = real[grouping]  # the images to augment, grouped by colour-op order
        per_image = flat[draw[order]]
        dtype = torch.float32 if images.dtype == torch.uint8 else images.dtype
        out = (
            images.new_zeros(images.shape, dtype=dtype)
            if mask is not None
            else images.new_empty(images.shape, dtype=dtype)
        )
        order = order.to(images.device)
        for start, stop in _chunks(group_sizes, PIXEL_CHUNK):
            p = per_image[start:stop]
            x = self._crop_resize(to_float_image(images[order[start:stop]]), p.crop)  # the gather is a copy: ours
            out.index_copy_(0, order[start:stop], self._pixel_ops(x, p))
        return out.reshape(*lead, *out.shape[-3:])

    @staticmethod
    def _jitter_groups(p: AugParams) -> tuple[torch.Tensor, list[int]]:
        """A stable permutation of ``p``'s images that puts those with the same colour-op order (or no jitter)
        side by side, and the sizes of those groups in that order."""
        code = ((p.order[:, 0] * 4 + p.order[:, 1]) * 4 + p.order[:, 2]) * 4 + p.order[:, 3]
        key = torch.where(p.jitter, code + 1, 0)
        perm = torch.argsort(key, stable=True)
        return perm, torch.unique_consecutive(key[perm], return_counts=True)[1].tolist()

    def augment_one(self, image: torch.Tensor, p: AugParams) -> torch.Tensor:
        """The plain reference of :meth:`apply`: one float (3, H, W) image in [0, 1] and one draw ``p`` (shape
        ()), no batching and no index bookkeeping. ``apply`` gives the same pixels image by image (tested)."""
        size = self.image_size
        x = image[None]
        top, left, h, w = p.crop.tolist()
        if (h, w) != (size, size):  # crop, then resize back (bilinear, antialias: torchvision's resized_crop)
            patch = x[:, :, top : top + h, left : left + w]
            x = F.interpolate(patch, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
        if p.jitter:  # the four colour ops in the drawn order; an op whose strength is 0 is skipped
            for j in p.order.tolist():
                if self.strengths[j] > 0:
                    x = COLOR_OPS[j](x, p.factors[j].view(1))
        if self.gray_p > 0 and p.gray:  # an op with probability 0 is off, whatever the params say
            x = rgb_to_grayscale(x).expand(-1, 3, -1, -1)
        if self.blur_p > 0 and p.blur:
            sigma = p.sigma.view(1, 1).expand(1, 2)
            x = gaussian_blur2d(x, (self.blur_kernel, self.blur_kernel), sigma, "reflect")
        if self.flip_p > 0 and p.flip:
            x = x.flip(-1)
        return x[0]

    def _crop_resize(self, x: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        """Crop each image's box (n, 4) and resize it back to image_size, all images of the chunk in one call
        (per-image boxes; SSL draws one per image). Images whose box is the whole image are left bit-for-bit as
        they are."""
        size = self.image_size
        boxes = boxes.to(x.device)
        idx = ((boxes[:, 2] != size) | (boxes[:, 3] != size)).nonzero().squeeze(1)
        if idx.numel() == 0:
            return x
        return x.index_copy_(0, idx, resized_crops(x[idx], boxes[idx], size))

    def _pixel_ops(self, x: torch.Tensor, p: AugParams) -> torch.Tensor:
        """Everything after the crop, in MoCo v2's order (Chen et al. 2020b): colour jitter, grayscale, blur,
        flip. ``p`` holds one draw per image of ``x``."""
        device = x.device
        if any(s > 0 for s in self.strengths):
            x = self._color_jitter(x, p.jitter.to(device), p.factors.to(device), p.order.to(device))
        if self.gray_p > 0:
            x = _apply_to(x, p.gray.to(device), lambda y, _: rgb_to_grayscale(y).expand(-1, 3, -1, -1))
        if self.blur_p > 0:
            sigma = p.sigma.to(device).unsqueeze(1).expand(-1, 2)  # (sigma_y, sigma_x), isotropic
            kernel = (self.blur_kernel, self.blur_kernel)
            x = _apply_to(x, p.blur.to(device), lambda y, idx: gaussian_blur2d(y, kernel, sigma[idx], "reflect"))
        if self.flip_p > 0:
            x = _apply_to(x, p.flip.to(device), lambda y, _: y.flip(-1))
        return x

    def _color_jitter(
        self, x: torch.Tensor, jitter: torch.Tensor, factors: torch.Tensor, order: torch.Tensor
    ) -> torch.Tensor:
        """torchvision's ColorJitter with a random order per image, in 4 stages: at stage k every jittered image
        applies its k-th op, so each op is one call per stage over all images that take it then (at most 16
        calls, whatever mix of the 24 orders the batch holds)."""
        if bool(jitter.all()) and bool((order == order[0]).all()):  # one order for the chunk (apply sorts by it)
            for j in order[0].tolist():
                if self.strengths[j] > 0:
                    x = COLOR_OPS[j](x, factors[:, j])
            return x
        for stage in range(4):
            for j in range(4):
                if self.strengths[j] == 0:  # torchvision skips an op whose strength is 0
                    continue
                idx = (jitter & (order[:, stage] == j)).nonzero().squeeze(1)
                if idx.numel():
                    x.index_copy_(0, idx, COLOR_OPS[j](x[idx], factors[idx, j]))  # in place: a chunk of ours
        return x


def _interpolation_matrices(start: torch.Tensor, length: torch.Tensor, size: int, full: int) -> torch.Tensor:
    """(n, size, full) matrices that resample each span ``[start, start + length)`` of a ``full``-sample axis
    to ``size`` samples, bilinear with align_corners=False, with the source indices and weights of PyTorch's
    upsampling. Spans are never longer than ``size`` here, so this is an upsampling, where antialiasing changes
    nothing."""
    scale = length.double() / size
    o = torch.arange(size, dtype=torch.float64, device=start.device)
    src = ((o[None] + 0.5) * scale[:, None] - 0.5).clamp(min=0)
    last = (length - 1)[:, None]
    i0 = torch.minimum(src.floor().long(), last)
    i1 = torch.minimum(i0 + 1, last)
    w1 = (src - i0).float()
    m = torch.zeros(len(start), size, full, device=start.device)
    m.scatter_add_(2, (start[:, None] + i0)[..., None], (1 - w1)[..., None])
    return m.scatter_add_(2, (start[:, None] + i1)[..., None], w1[..., None])


def resized_crops(x: torch.Tensor, boxes: torch.Tensor, size: int) -> torch.Tensor:
    """torchvision's ``resized_crop`` (bilinear, antialias) of (n, C, H, W) images, each with its own (top,
    left, h, w) box no larger than ``size``, as two batched matrix products (rows @ image @ columns^T): one call
    for the whole batch instead of one ``F.interpolate`` per image, with the same pixels (tests/test_augment.py)."""
    _, _, height, width = x.shape
    top, left, h, w = boxes.long().to(x.device).unbind(1)
    cols = _interpolation_matrices(left, w, size, width).to(x.dtype)  # (n, size, W)
    rows = _interpolation_matrices(top, h, size, height).to(x.dtype)  # (n, size, H)
    return torch.matmul(rows[:, None], torch.matmul(x, cols.transpose(1, 2)[:, None]))


def adjust_hue_turns(x: torch.Tensor, hue: torch.Tensor) -> torch.Tensor:
    """torchvision's adjust_hue (shift the HSV hue by ``hue`` turns, keep S and V) for (N, 3, H, W) in [0, 1]
    with one shift per image. Deviation: we use this closed form (hue from torchvision's _rgb2hsv, then
    RGB = V - V*S*clamp(min(k, 4 - k), 0, 1) with k = (n + 6h) mod 6, n = 5, 3, 1) instead of kornia's
    adjust_hue, which round-trips through a full HSV image and is about 2x slower here; both agree with
    torchvision to ~1e-6."""
    r, g, b = x.unbind(-3)
    maxc = x.amax(dim=-3)
    chroma = maxc - x.amin(dim=-3)
    safe = torch.where(chroma > 0, chroma, torch.ones_like(chroma))  # grey pixels: any hue, chroma 0 anyway
    rc, gc, bc = (maxc - r) / safe, (maxc - g) / safe, (maxc - b) / safe
    hr = (maxc == r) * (bc - gc)
    hg = ((maxc == g) & (maxc != r)) * (2.0 + rc - bc)
    hb = ((maxc != g) & (maxc != r)) * (4.0 + gc - rc)
    h = torch.remainder((hr + hg + hb) / 6.0 + hue.view(-1, 1, 1), 1.0)
    n = torch.tensor([5.0, 3.0, 1.0], device=x.device, dtype=x.dtype).view(1, 3, 1, 1)
    k = torch.remainder(n + 6.0 * h.unsqueeze(-3), 6.0)
    return maxc.unsqueeze(-3) - chroma.unsqueeze(-3) * torch.clamp(torch.minimum(k, 4.0 - k), 0.0, 1.0)


# ColorJitter's four ops, indexed as AugParams.factors and .order: brightness, contrast, saturation, hue.
COLOR_OPS = (
    adjust_brightness_accumulative,
    adjust_contrast_with_mean_subtraction,
    adjust_saturation_with_gray_subtraction,
    adjust_hue_turns,
)


def _chunks(group_sizes: list[int], size: int) -> list[tuple[int, int]]:
    """(start, stop) chunks of at most ``size`` images over consecutive groups: a chunk splits a group only
    when the group alone is larger than ``size``, and small groups share a chunk (SSL's per-image draws)."""
    chunks, start, stop = [], 0, 0
    for group in group_sizes:
        if stop - start + group > size and stop > start:  # the group does not fit: close the chunk
            chunks.append((start, stop))
            start = stop
        stop += group
        while stop - start > size:  # a group larger than a chunk fills whole chunks
            chunks.append((start, start + size))
            start += size
    return chunks + ([(start, stop)] if stop > start else [])


def _expand_mask(mask: torch.Tensor, lead: tuple[int, ...] | torch.Size) -> torch.Tensor:
    """A (B, T) mask spread over the remaining leading dims, e.g. to (B, T, V)."""
    lead = tuple(lead)
    if tuple(mask.shape) != lead[: mask.ndim]:
        raise ValueError(f"augment mask of shape {tuple(mask.shape)} must be a leading part of {lead}")
    return mask.bool().reshape(*mask.shape, *([1] * (len(lead) - mask.ndim))).expand(lead)


def _apply_to(
    x: torch.Tensor, selected: torch.Tensor, op: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
) -> torch.Tensor:
    """x with ``op(x[idx], idx)`` written, in place, at the selected images; the others stay bit-for-bit as they
    were. ``x`` is always the augmentation's own working copy, never a caller's tensor."""
    idx = selected.nonzero().squeeze(1)
    if idx.numel() == 0:
        return x
    return x.index_copy_(0, idx, op(x[idx], idx))


class WeakAugment(ImageAugment):
    """Appendix B: RandomResizedCrop(scale=(0.8, 1.0)) + ColorJitter(0.2, 0.2, 0.2, 0.2), for RL."""

    def __init__(self, mode: AugMode = "episodic", image_size: int = 64, num_views: int = 4) -> None:
        super().__init__(
            mode=mode,
            image_size=image_size,
            num_views=num_views,
            crop_scale=(0.8, 1.0),
            brightness=0.2,
            contrast=0.2,
            saturation=0.2,
            hue=0.2,
            jitter_p=1.0,
        )


class StrongAugment(ImageAugment):
    """Appendix C: RRC(scale=(0.2, 1.0)), ColorJitter(0.4, 0.4, 0.4, 0.4) p=0.8, grayscale p=0.2, Gaussian
    blur kernel 11 sigma (0.1, 2.0) p=0.5, horizontal flip p=0.5 (p=0.5 is torchvision's default; the paper
    gives none). For SSL (section 4.4), or in RL for Figure 5's strong-augmentation variant."""

    def __init__(self, mode: AugMode = "episodic", image_size: int = 64, num_views: int = 4) -> None:
        super().__init__(
            mode=mode,
            image_size=image_size,
            num_views=num_views,
            crop_scale=(0.2, 1.0),
            brightness=0.4,
            contrast=0.4,
            saturation=0.4,
            hue=0.4,
            jitter_p=0.8,
            gray_p=0.2,
            blur_p=0.5,
            blur_kernel=11,
            blur_sigma=(0.1, 2.0),
            flip_p=0.5,
        )
