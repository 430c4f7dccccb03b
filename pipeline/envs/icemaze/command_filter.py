"""The velocity-command filter between the policy and the trot gait.

A quadruped controller does not hand a new velocity command straight to its gait: a step from walking forward
to walking backwards, or from turning left to turning right, tips the trunk over. Real controllers low-pass and
rate-limit the command, and so does this one: the command the policy holds for a control step is passed through
a first-order low-pass of time constant ``time_constant``, whose change per second is then capped at ``rate_limit``
(per component: vx, vy, yaw_rate). For a step command the filtered value first ramps at the rate limit, then
closes in exponentially, so it rises monotonically and never overshoots.

The filter runs at the gait's tick rate and is evaluated in closed form over all ticks of a control step at once
(numpy, no per-tick Python); :meth:`CommandFilter.run_reference` is the same filter one tick at a time, for tests.
"""

from __future__ import annotations

import numpy as np


class CommandFilter:
    """Rate-limited first-order low-pass on [vx, vy, yaw_rate]; its state is the last filtered command.

    ``time_constant`` 0 means no low-pass (a pure rate limit); ``enabled=False`` passes commands through
    unchanged (the ablation).
    """

    def __init__(self, time_constant: float, rate_limit: np.ndarray, enabled: bool = True) -> None:
        self.time_constant = float(time_constant)
        self.rate_limit = np.asarray(rate_limit, dtype=np.float64).reshape(3)
        self.enabled = enabled
        self.value = np.zeros(3)

    def reset(self, value: np.ndarray | None = None) -> None:
        """Start from ``value`` (default: standing still, the robot's state after a reset)."""
        self.value = np.zeros(3) if value is None else np.asarray(value, dtype=np.float64).reshape(3).copy()

    def run(self, target: np.ndarray, dts: np.ndarray) -> np.ndarray:
        """Filtered command after each tick, (T, 3), for ``target`` held over ticks of length ``dts`` (T,).

        The low-pass asks for a change of ``|error| * (1 - a)`` in a tick (``a = exp(-dt / tau)``), which shrinks
        as the error does; so the rate limit binds for a first stretch of ticks and never again. That stretch is a
        straight ramp, and the rest is a geometric decay towards the target: both have closed forms.
        """
        target = np.asarray(target, dtype=np.float64).reshape(3)
        dts = np.asarray(dts, dtype=np.float64).reshape(-1)
        if not self.enabled:
            out = np.tile(target, (len(dts), 1))
        elif np.allclose(dts, dts[0]):
            out = self._run_uniform(target, float(dts[0]), len(dts))
        else:
            out = self.run_reference(target, dts, update=False)
        if len(out):
            self.value = out[-1].copy()
        return out

    def _run_uniform(self, target: np.ndarray, dt: float, ticks: int) -> np.ndarray:
        """Closed form for ``ticks`` equal ticks of ``dt``: the ramp at the rate limit, then the decay."""
        keep = np.exp(-dt / self.time_constant) if self.time_constant > 0 else 0.0
        error = target - self.value
        size, sign = np.abs(error), np.sign(error)
        max_step = self.rate_limit * dt
        # Ticks whose low-pass step would exceed the limit: while |error| > band, the ramp moves max_step a tick.
        band = max_step / (1.0 - keep)
        ramp_ticks = np.clip(np.ceil((size - band) / max_step), 0, ticks)  # (3,)
        k = np.arange(1, ticks + 1)[:, None]  # (T, 1)
        ramped = np.minimum(k, ramp_ticks)
        after_ramp = target - sign * (size - ramp_ticks * max_step)  # value when the ramp ends
        decay = keep ** np.maximum(k - ramp_ticks, 0)
        on_ramp = self.value + sign * ramped * max_step
        return np.where(k <= ramp_ticks, on_ramp, target + (after_ramp - target) * decay)

    def run_reference(self, target: np.ndarray, dts: np.ndarray, update: bool = True) -> np.ndarray:
        """The same filter, one tick at a time: the definition the closed form must match."""
        value = self.value.copy()
        out = np.empty((len(dts), 3))
        for i, dt in enumerate(np.asarray(dts, dtype=np.float64)):
            if self.enabled:
                keep = np.exp(-dt / self.time_constant) if self.time_constant > 0 else 0.0
                wanted = (target - value) * (1.0 - keep)
                value = value + np.clip(wanted, -self.rate_limit * dt, self.rate_limit * dt)
            else:
                value = np.asarray(target, dtype=np.float64).copy()
            out[i] = value
        if update and len(out):
            self.value = out[-1].copy()
        return out
