"""What the motion model cannot follow in the GPS velocity: covariance matching.

Waves and sway move a small boat by tenths of a m/s within seconds, which a
speed-along-the-heading-plus-current model leaves in the GPS velocity's innovations. Their
excess over what the filter predicts (H P H' + the receiver's variance) is averaged with an
exponential memory and added to the measurement's variance, so those velocities are weighed
for what they are instead of being gated out (Mehra's covariance matching).
"""

from __future__ import annotations


class InnovationExcess:
    """The running per-axis variance of `dims`-D innovations beyond their prediction."""

    def __init__(self, memory_s: float, max_step_s: float = 1.0, dims: int = 2) -> None:
        self.memory_s, self.max_step_s, self.dims = memory_s, max_step_s, dims
        self.excess = 0.0
        self._t: float | None = None

    def update(self, t: float, innovation_sq: float, predicted: float, base: float) -> float:
        """Take one innovation at time `t` (s): its squared norm, the trace of H P H' and the
        receiver's per-axis variance `base`; return the per-axis variance to use, base plus
        the excess. A wild value (beyond 9x the expected) is clipped, not averaged in."""
        dt = 0.0 if self._t is None else min(max(t - self._t, 0.0), self.max_step_s)
        self._t = t
        sample = (innovation_sq - predicted) / self.dims - base  # per axis
        limit = 9.0 * (base + self.excess + predicted / self.dims)
        alpha = min(1.0, dt / self.memory_s)
        self.excess = max(0.0, self.excess + alpha * (min(sample, limit) - self.excess))
        return base + self.excess
