"""Does a room-type probe trained on GL images read Warp images the same way? The semantic half of the
GL/Warp agreement metric; the pixel half is :mod:`pipeline.envs.render_agreement`.

The probe views of both splits are rendered at the same poses by both renderers. A linear probe on a frozen
encoder is trained on the GL train views only, then scored on the GL and on the Warp validation views: the gap
between the two accuracies, and how often the probe predicts the same class for a pose under both renderers,
say whether a GL-trained model transfers to Warp observations.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.envs.imagenav.env import ROOM_TYPES
from probes.dataset import (
    ProbeDataConfig,
    ProbeDataset,
    ProbeScene,
    ProbeSplit,
    per_scene_counts,
    sample_poses,
    scene_rng,
)
from probes.linear import FrozenEncoderClassifier, ProbeConfig, evaluate, fit_classifier, predict

# A GL-trained probe must score within this much top-1 on Warp views, and predict the same class for most poses.
MAX_TOP1_GAP = 0.05
MIN_SAME_PREDICTION = 0.85


@dataclass(frozen=True)
class ProbeAgreement:
    gl_top1: float  # the GL-trained probe on GL validation views
    warp_top1: float  # the same probe on Warp renders of the same poses
    same_prediction: float  # share of validation poses predicted the same under both renderers
    images: int  # validation views compared

    @property
    def top1_gap(self) -> float:
        return self.warp_top1 - self.gl_top1

    def within_limits(self) -> bool:
        return abs(self.top1_gap) <= MAX_TOP1_GAP and self.same_prediction >= MIN_SAME_PREDICTION


def render_split_pair(cfg: ProbeDataConfig, split: str) -> tuple[ProbeSplit, ProbeSplit]:
    """A probe split's views by GL and by Warp at the same poses (the poses :mod:`probes.dataset` draws)."""
    scene_ids = cfg.scene_ids(split)
    gl_cfg, warp_cfg = (dataclasses.replace(cfg, renderer=r) for r in ("gl", "warp"))  # whatever cfg.renderer is
    parts: dict[str, list[np.ndarray]] = {"gl": [], "warp": [], "labels": [], "scenes": [], "poses": []}
    for scene_id, count in zip(scene_ids, per_scene_counts(cfg.images(split), len(scene_ids)), strict=True):
        if count == 0:
            continue
        gl_scene = ProbeScene(scene_id, gl_cfg)
        poses = np.array(sample_poses(gl_scene, count, scene_rng(cfg.seed, split, scene_id)), np.float64)
        parts["gl"].append(gl_scene.render_poses(poses[:, :3]))
        gl_scene.close()
        warp_scene = ProbeScene(scene_id, warp_cfg)
        parts["warp"].append(warp_scene.render_poses(poses[:, :3]))
        warp_scene.close()
        parts["labels"].append(poses[:, 3].astype(np.int64))
        parts["scenes"].append(np.full(count, scene_id, np.int64))
        parts["poses"].append(poses[:, :3].astype(np.float32))
    labels, scenes, poses = (np.concatenate(parts[k]) for k in ("labels", "scenes", "poses"))
    return (
        ProbeSplit(np.concatenate(parts["gl"]), labels, scenes, poses),
        ProbeSplit(np.concatenate(parts["warp"]), labels, scenes, poses),
    )


def probe_agreement(
    data_cfg: ProbeDataConfig, probe_cfg: ProbeConfig, encoder: torch.nn.Module, progress: bool = False
) -> ProbeAgreement:
    """Train a linear probe of ``encoder`` on GL views and score it on GL and Warp views of the same poses."""
    gl_train, _ = render_split_pair(data_cfg, "train")
    gl_val, warp_val = render_split_pair(data_cfg, "val")
    classes = tuple(ROOM_TYPES)
    data = ProbeDataset(Path("."), gl_train, gl_val, classes, {})
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(probe_cfg.seed)
        model = FrozenEncoderClassifier(encoder, len(classes))
    size = int(getattr(encoder, "image_size", gl_train.images.shape[1]))
    gl_result = fit_classifier(model, list(model.head.parameters()), data, size, probe_cfg, "gl probe", progress)
    warp_result = evaluate(model, warp_val, classes, size, probe_cfg.batch_size)
    gl_pred = predict(model, torch.from_numpy(gl_val.images), size, probe_cfg.batch_size).argmax(1)
    warp_pred = predict(model, torch.from_numpy(warp_val.images), size, probe_cfg.batch_size).argmax(1)
    return ProbeAgreement(
        gl_top1=gl_result.top1,
        warp_top1=warp_result.top1,
        same_prediction=float((gl_pred == warp_pred).float().mean()),
        images=len(gl_val),
    )
