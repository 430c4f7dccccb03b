"""One complete episode in memory, and the recorder that builds it step by step inside an actor.

Alignment (the LeRobot convention): frame ``t`` holds the observation ``o_t`` the policy acted on, the ``info``
that came with ``o_t``, the action ``a_t`` and its behaviour-policy log-prob/value, and the outcome of that
action under ``next.*`` (reward, done flags). The ``info`` after the last action has no frame; it is kept in
``meta["final_info"]`` so :meth:`Episode.next_info` can give post-step values for every frame, which is what
rewards are recomputed from (e.g. dense ImageNav reward needs the geodesic distance before and after a step).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.jsonsafe import to_jsonable
from pipeline.store.schema import Feature, Schema


@dataclass
class Episode:
    """A complete episode: ``data[name]`` is an array of shape ``(T, *feature.shape)`` per field.

    Fields constant within the episode (the ImageNav goal panorama) are read-only broadcast views of a single
    frame, so every frame has them at the memory cost of one. ``meta`` is the per-episode metadata (episode id,
    scene, split, difficulty, poses, seeds, outcome, ``final_info``); ``shard`` names the shard it came from.
    """

    data: dict[str, np.ndarray]
    meta: dict[str, Any]
    shard: str = ""

    def __len__(self) -> int:
        return int(self.meta["steps"])

    def next_info(self, key: str) -> np.ndarray:
        """``info.<key>`` after each step, shape ``(T, ...)``: frame t+1's value, the final info for the last."""
        values = self.data[f"info.{key}"]
        final = np.asarray(self.meta["final_info"][key], dtype=values.dtype).reshape(values.shape[1:])
        return np.concatenate([values[1:], final[None]], axis=0)


def _source_value(feature: Feature, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
    kind, _, rest = feature.source.partition(":")
    if kind == "obs":
        key, _, view = rest.partition(":")
        value = obs[key] if not view else obs[key][int(view)]
    else:
        value = info[rest]
    return np.asarray(value, dtype=feature.dtype).reshape(feature.shape)


@dataclass
class EpisodeRecorder:
    """Collects the frames of one episode of one (non-batched) env; :meth:`finish` returns the Episode."""

    schema: Schema
    meta: dict[str, Any]
    _frames: dict[str, list[np.ndarray]] = field(default_factory=dict)
    _constants: dict[str, np.ndarray] = field(default_factory=dict)
    _rewards: float = 0.0

    def add_step(
        self,
        obs: dict[str, np.ndarray],
        info: dict[str, Any],
        action: Any,
        log_prob: float,
        value: float,
        version: int,
        reward: float,
        terminated: bool,
        truncated: bool,
    ) -> None:
        """Record frame t: observation and info before the action, the action, and its outcome."""
        outcome = {
            "action": action,
            "reward": reward,
            "done": terminated or truncated,
            "terminated": terminated,
            "truncated": truncated,
            "log_prob": log_prob,
            "value": value,
            "version": version,
        }
        for feature in self.schema.features:
            if feature.constant:
                if feature.name not in self._constants:
                    self._constants[feature.name] = _source_value(feature, obs, info).copy()
                continue
            if feature.source in outcome:
                arr = np.asarray(outcome[feature.source], dtype=feature.dtype).reshape(feature.shape)
            else:
                arr = _source_value(feature, obs, info)
            self._frames.setdefault(feature.name, []).append(arr.copy() if arr.base is not None else arr)
        self._rewards += float(reward)

    def finish(self, final_info: dict[str, Any]) -> Episode:
        """Stack the frames and fill the outcome metadata from the info after the last action."""
        steps = len(self._frames["action"])
        data = {name: np.stack(frames) for name, frames in self._frames.items()}
        for name, frame in self._constants.items():
            data[name] = np.broadcast_to(frame, (steps, *frame.shape))
        meta = dict(self.meta)
        for key in self.schema.outcome_info:
            if key in final_info:
                meta[key] = to_jsonable(final_info[key])
        meta["steps"] = steps
        meta["return"] = self._rewards
        meta["terminated"] = bool(data["next.terminated"][-1, 0])
        meta["truncated"] = bool(data["next.truncated"][-1, 0])
        step_keys = [f.source.partition(":")[2] for f in self.schema.features if f.source.startswith("info:")]
        meta["final_info"] = {k: to_jsonable(final_info[k]) for k in step_keys if k in final_info}
        ordered = {name: data[name] for name in self.schema.names}
        return Episode(data=ordered, meta=to_jsonable(meta))
