"""Optimal one-to-one assignment (the linear assignment problem), for matching people: 2D people to
3D tracks per view, estimated people to ground truth in the metrics, people to tracks over time.

``linear_sum_assignment`` has SciPy's interface and result (SciPy is not a dependency of lt_core):
the Hungarian method with row and column potentials and shortest augmenting paths, O(n^2 m) for an
n x m matrix (n <= m), which is instant for the few people a frame holds. ``gated_assignment`` adds
what every caller here needs: pairs costing ``gate`` or more, or infinite, are never made.
"""

from __future__ import annotations

import numpy as np

__all__ = ["gated_assignment", "linear_sum_assignment"]


def linear_sum_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the minimum-cost complete matching of a (n, m) cost matrix.

    Every row is matched when n <= m, every column otherwise (min(n, m) pairs). Costs must be
    finite: give a forbidden pair a large finite cost, or use :func:`gated_assignment`.

    Returns:
        (rows, cols): int arrays of length min(n, m), rows ascending; the pairs are
        ``(rows[k], cols[k])``.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2:
        raise ValueError(f"cost must be a 2D matrix, got shape {cost.shape}")
    if not np.isfinite(cost).all():
        raise ValueError("cost must be finite (use gated_assignment for forbidden pairs)")
    n, m = cost.shape
    if n == 0 or m == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    transposed = n > m
    if transposed:
        cost, (n, m) = cost.T, (m, n)
    # Rows 1..n are added one at a time; column 0 is a virtual column holding the row being
    # added. u, v are the dual potentials; owner[j] is the row matched to column j (0: none).
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    owner = np.zeros(m + 1, dtype=np.int64)
    via = np.zeros(m + 1, dtype=np.int64)
    for row in range(1, n + 1):
        owner[0] = row
        j0 = 0
        reduced = np.full(m + 1, np.inf)  # shortest reduced cost to each column so far
        done = np.zeros(m + 1, dtype=bool)
        while True:
            done[j0] = True
            i0 = owner[j0]
            free = ~done[1:]
            step = cost[i0 - 1] - u[i0] - v[1:]
            better = free & (step < reduced[1:])
            reduced[1:] = np.where(better, step, reduced[1:])
            via[1:] = np.where(better, j0, via[1:])
            candidates = np.where(free, reduced[1:], np.inf)
            j1 = int(np.argmin(candidates)) + 1
            delta = candidates[j1 - 1]
            # Shift the potentials: the visited columns' rows up, their columns down.
            u[owner[done]] += delta
            v[done] -= delta
            reduced[1:] = np.where(free, reduced[1:] - delta, reduced[1:])
            j0 = j1
            if owner[j0] == 0:
                break
        while j0:  # augment along the path back to the virtual column
            j1 = via[j0]
            owner[j0] = owner[j1]
            j0 = j1
    cols = np.flatnonzero(owner[1:])
    rows = owner[1:][cols] - 1
    if transposed:
        rows, cols = cols, rows
    order = np.argsort(rows)
    return rows[order].astype(np.int64), cols[order].astype(np.int64)


def gated_assignment(
    cost: np.ndarray, gate: float = np.inf, unmatched_cost: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost matching that only makes pairs costing less than ``gate`` (and finite).

    Two rules for what counts as best:

    - ``unmatched_cost`` None: as many allowed pairs as possible, then the least total cost (the
      forbidden pairs get a cost above any sum of allowed ones). What the metrics want: every
      prediction within the gate of a ground-truth person is a hit.
    - ``unmatched_cost`` c: each row may also stay unmatched at cost c, so a pair is made only where
      it beats leaving its row and column apart (c <= gate makes c the effective gate). What
      association wants: two rows must not take each other's columns at a higher total cost
      just to both be matched.

    Returns:
        (rows, cols) of the pairs made, rows ascending.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2:
        raise ValueError(f"cost must be a 2D matrix, got shape {cost.shape}")
    if unmatched_cost is not None and not (np.isfinite(unmatched_cost) and unmatched_cost >= 0):
        raise ValueError(f"unmatched_cost must be a finite number >= 0, got {unmatched_cost!r}")
    allowed = np.isfinite(cost) & (cost < gate)
    if not allowed.any():
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    finite = np.where(allowed, cost, 0.0)
    n, m = cost.shape
    if unmatched_cost is None:
        big = 1.0 + 2.0 * np.abs(finite).sum() * max(cost.shape)
        rows, cols = linear_sum_assignment(np.where(allowed, cost, big))
    else:
        # One "unmatched" column per row, at unmatched_cost for its own row only.
        big = 1.0 + 2.0 * (np.abs(finite).sum() + unmatched_cost * n) * (n + m)
        dummy = np.full((n, n), big)
        np.fill_diagonal(dummy, unmatched_cost)
        rows, cols = linear_sum_assignment(np.concatenate([np.where(allowed, cost, big), dummy], axis=1))
        real = cols < m
        rows, cols = rows[real], cols[real]
    keep = allowed[rows, cols]
    return rows[keep], cols[keep]
