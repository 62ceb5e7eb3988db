"""One-Euro filter (Casiez, Roussel, Vogel, CHI 2012) for 3D skeletons, one filter per joint.

The filter is a first-order low-pass whose cutoff grows with the speed of the signal:

    cutoff = min_cutoff + beta * |dx/dt|        (|.| of the joint's 3D velocity, filtered)
    alpha  = 1 / (1 + 1 / (2 pi cutoff dt))
    x_hat  = x_hat_prev + alpha * (x - x_hat_prev)

so a still joint is smoothed hard (little jitter) and a fast one is followed closely (little lag).
The speed is estimated from the new sample and the previous filtered position, and itself
low-passed at ``d_cutoff``. One
cutoff is used for the three coordinates of a joint (from the norm of its velocity), so the
filter does not depend on the orientation of the world frame.

Units: ``min_cutoff`` and ``d_cutoff`` in Hz; ``beta`` in 1 / (unit of x), i.e. with positions in
metres a beta of 1 raises the cutoff by 1 Hz per m/s. Time in seconds.

Invalid joints (``valid`` False or non-finite) restart that joint's filter: the next valid
position is passed through unchanged. A time step that is not positive (a repeated or
backward stamp, e.g. a looping bag) or longer than ``max_gap`` restarts all joints.
"""

from __future__ import annotations

import math

import numpy as np


class OneEuroFilter:
    """One-Euro filter over arrays of points ``(J, D)`` (J independent points of dimension D).

    Args:
        min_cutoff: cutoff frequency at zero speed, Hz (> 0).
        beta: speed coefficient (>= 0); 0 gives a plain low-pass at ``min_cutoff``.
        d_cutoff: cutoff of the speed estimate, Hz (> 0).
        max_gap: seconds between samples after which the filter restarts (None: never).
    """

    def __init__(
        self, min_cutoff: float = 1.0, beta: float = 0.0, d_cutoff: float = 1.0, max_gap: float | None = None
    ) -> None:
        self.min_cutoff = _positive("min_cutoff", min_cutoff)
        self.beta = _non_negative("beta", beta)
        self.d_cutoff = _positive("d_cutoff", d_cutoff)
        self.max_gap = None if max_gap is None else _positive("max_gap", max_gap)
        self.reset()

    def reset(self) -> None:
        """Forget the history (tracking lost, stamps jumped)."""
        self._t: float | None = None
        self._x: np.ndarray | None = None  # (J, D) filtered positions, NaN where no history
        self._dx: np.ndarray | None = None  # (J, D) filtered velocity

    @property
    def initialised(self) -> bool:
        return self._t is not None

    @staticmethod
    def _alpha(cutoff, dt: float):
        # alpha = dt / (dt + tau), tau = 1 / (2 pi f_c): the exact discretisation of a first-order
        # low-pass at that cutoff for a sample interval dt.
        tau = 1.0 / (2.0 * math.pi * cutoff)
        return dt / (dt + tau)

    def __call__(self, t: float, x, valid=None) -> np.ndarray:
        """Filter one sample.

        Args:
            t: sample time, seconds.
            x: ``(J, D)`` positions.
            valid: optional ``(J,)`` bool; False (or a non-finite row of x) means no measurement.

        Returns:
            ``(J, D)`` float64 filtered positions; NaN where the input is invalid.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2:
            raise ValueError(f"x must have shape (J, D), got {x.shape}")
        if not math.isfinite(t):
            raise ValueError(f"t must be a finite number of seconds, got {t!r}")
        ok = np.isfinite(x).all(axis=1)
        if valid is not None:
            valid = np.asarray(valid, dtype=bool)
            if valid.shape != (x.shape[0],):
                raise ValueError(f"valid must have shape ({x.shape[0]},), got {valid.shape}")
            ok &= valid

        if self._t is not None and self._x is not None and self._x.shape != x.shape:
            self.reset()  # another skeleton layout: nothing to carry over
        if self._t is not None:
            dt = t - self._t
            if dt <= 0.0 or (self.max_gap is not None and dt > self.max_gap):
                self.reset()
        out = np.full_like(x, np.nan)
        if self._t is None:
            self._x = np.where(ok[:, None], x, np.nan)
            self._dx = np.zeros_like(x)
            self._t = float(t)
            out[ok] = x[ok]
            return out

        dt = t - self._t
        prev_x, prev_dx = self._x, self._dx
        has_history = ok & np.isfinite(prev_x).all(axis=1)
        fresh = ok & ~has_history

        new_x = np.full_like(x, np.nan)
        new_dx = np.zeros_like(x)
        if has_history.any():
            xs, px, pdx = x[has_history], prev_x[has_history], prev_dx[has_history]
            a_d = self._alpha(self.d_cutoff, dt)
            dx = pdx + a_d * ((xs - px) / dt - pdx)
            cutoff = self.min_cutoff + self.beta * np.linalg.norm(dx, axis=1, keepdims=True)
            filtered = px + self._alpha(cutoff, dt) * (xs - px)
            new_x[has_history] = filtered
            new_dx[has_history] = dx
        new_x[fresh] = x[fresh]
        self._x, self._dx, self._t = new_x, new_dx, float(t)
        out[ok] = new_x[ok]
        return out


def _positive(name: str, value) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


def _non_negative(name: str, value) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return value
