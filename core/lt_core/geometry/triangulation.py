"""Batched, differentiable multi-view triangulation: the paper's (weighted) DLT and the RANSAC baseline.

Every function broadcasts over arbitrary leading dimensions and runs as a handful of tensor
operations, whatever the number of joints, views or samples.

Linear (DLT) triangulation
--------------------------
For view ``c`` with projection matrix ``P_c`` and 2D point ``(x, y)`` the two rows
``x * P_c[2] - P_c[0]`` and ``y * P_c[2] - P_c[1]`` are stacked into ``A`` (2V x 4); each view's rows
are multiplied by its weight ``w_c`` (paper, Eq. 4) and the homogeneous point is the unit vector
``y`` minimising ``|(w o A) y|``, i.e. the last right singular vector, then ``X = y[:3] / y[3]``.
No row is re-normalised: with weights the solution is exactly the paper's weighted least-squares
one, and without weights exactly the unweighted published one.

How it is solved (``solver="eig"``, the default). ``torch.linalg.svd`` on many tiny matrices is
dominated by per-matrix LAPACK overhead, and an eigendecomposition of ``A^T A`` in float32 is
useless in millimetre worlds (the translation column of ``A`` is ~1e3 times larger than the
others, so ``A^T A`` has a condition number ~1e12). We therefore

1. scale the four columns of ``A`` to unit norm (``A D``); this is a change of variables
   ``y = D z``, not a change of the problem, so it leaves the solution untouched;
2. form the 4x4 matrix ``Mt = D A^T A D`` (unit diagonal, well conditioned);
3. run inverse iteration ``z <- Mt^{-1} D^2 z``, which is exactly inverse iteration on ``A^T A`` for
   ``y = D z`` and converges to its smallest eigenvector, using the closed-form adjugate of ``Mt``
   (``adj(Mt) = det(Mt) Mt^{-1}``, finite even when ``Mt`` is singular, as in noiseless data);
   the start is the adjugate column with the largest diagonal, already within
   ``O(lambda_4 / lambda_3)`` of the answer, so a few iterations suffice; the rare slowly
   converging entries (``lambda_4 ~ lambda_3``) switch to repeated squaring of the iteration;
4. differentiate with the analytic derivative of an eigenvector (custom backward, again solved in
   the equilibrated coordinates), so gradients are exact and cheap.

Measured on 2 shared CPU cores (17,000 4-view triangulations, float32, 1 thread): ~20 ms, about
10x faster than batched ``torch.linalg.svd`` and ~80x faster than a per-joint loop, and more
accurate (max 1e-3 mm from a float64 SVD, against 0.2 mm for a float32 SVD).
``solver="svd"`` runs ``torch.linalg.svd`` on ``A`` instead (reference / cross-check).

Validity. A result is invalid (``NaN`` point, ``valid=False``) when fewer than two usable views
remain (masked, zero weight, or non-finite input), when the system is rank-deficient (its
equilibrated normal matrix has a second near-zero eigenvalue: coincident camera centres, a point
on the baseline, ...), or when the solution is at infinity (``w ~ 0``, e.g. parallel rays).
Invalid entries never leak ``NaN`` into the gradients of valid ones.
"""

from __future__ import annotations

import functools
import itertools
from typing import NamedTuple

import torch
from torch import Tensor

from lt_core.geometry.projection import project_points, to_homogeneous

__all__ = [
    "Triangulation",
    "RansacTriangulation",
    "triangulate_dlt",
    "reprojection_errors",
    "triangulate_ransac",
    "DLT_SOLVERS",
]

DLT_SOLVERS = ("eig", "svd")


class Triangulation(NamedTuple):
    """Result of :func:`triangulate_dlt`: ``points`` (..., 3), ``valid`` (...) bool."""

    points: Tensor
    valid: Tensor


class RansacTriangulation(NamedTuple):
    """Result of :func:`triangulate_ransac`: ``points`` (..., 3), ``inliers`` (..., V), ``valid`` (...)."""

    points: Tensor
    inliers: Tensor
    valid: Tensor


# ----------------------------------------------------------------------------------------------
# Small closed-form 4x4 linear algebra (vectorised over the batch; LAPACK's per-matrix overhead
# dominates at these sizes).


def _pair_minors(r0: Tensor, r1: Tensor) -> dict[tuple[int, int], Tensor]:
    """2x2 minors ``r0[i] r1[j] - r1[i] r0[j]`` of two rows (4, N), for all column pairs i < j."""
    # Column pairs at offset k = 1, 2, 3 come from shifted slices: three ops instead of six gathers.
    out = {}
    for k in (1, 2, 3):
        m = r0[: 4 - k] * r1[k:] - r1[: 4 - k] * r0[k:]
        for i in range(4 - k):
            out[(i, i + k)] = m[i]
    return out


def _adjugate4(a: Tensor) -> Tensor:
    """Adjugate of symmetric 4x4 matrices stored entry-major, (4, 4, N): ``adj(a) a = det(a) I``.

    Entry-major ("structure of arrays") layout keeps every operation a contiguous vector op.
    Laplace expansion by complementary minors: the cofactors of rows 0, 1 are built from the 2x2
    minors ``c`` of rows 2, 3, those of rows 2, 3 from the minors ``s`` of rows 0, 1. By symmetry only
    the upper triangle is computed.
    """
    s = _pair_minors(a[0], a[1])
    c = _pair_minors(a[2], a[3])
    a0, a1, a2, a3 = a[0], a[1], a[2], a[3]
    i00 = a1[1] * c[2, 3] - a1[2] * c[1, 3] + a1[3] * c[1, 2]
    i01 = -a0[1] * c[2, 3] + a0[2] * c[1, 3] - a0[3] * c[1, 2]
    i02 = a3[1] * s[2, 3] - a3[2] * s[1, 3] + a3[3] * s[1, 2]
    i03 = -a2[1] * s[2, 3] + a2[2] * s[1, 3] - a2[3] * s[1, 2]
    i11 = a0[0] * c[2, 3] - a0[2] * c[0, 3] + a0[3] * c[0, 2]
    i12 = -a3[0] * s[2, 3] + a3[2] * s[0, 3] - a3[3] * s[0, 2]
    i13 = a2[0] * s[2, 3] - a2[2] * s[0, 3] + a2[3] * s[0, 2]
    i22 = a3[0] * s[1, 3] - a3[1] * s[0, 3] + a3[3] * s[0, 1]
    i23 = -a2[0] * s[1, 3] + a2[1] * s[0, 3] - a2[3] * s[0, 1]
    i33 = a2[0] * s[1, 2] - a2[1] * s[0, 2] + a2[2] * s[0, 1]
    return torch.stack([i00, i01, i02, i03, i01, i11, i12, i13, i02, i12, i22, i23, i03, i13, i23, i33]).view(
        4, 4, -1
    )


def _matvec4(a: Tensor, v: Tensor) -> Tensor:
    """(4, 4, N) @ (4, N) -> (4, N)."""
    return (a * v.unsqueeze(0)).sum(1)


def _matmul4(a: Tensor, b: Tensor) -> Tensor:
    """(4, 4, N) @ (4, 4, N) -> (4, 4, N)."""
    return (a.unsqueeze(2) * b.unsqueeze(0)).sum(1)


def _solve4(a: Tensor, b: Tensor) -> Tensor:
    """Solve symmetric (4, 4, N) x = (4, N) by the adjugate (well-conditioned systems only)."""
    adj = _adjugate4(a)
    det = (a[0] * adj[:, 0]).sum(0)
    return _matvec4(adj, b) / det


def _normalize(v: Tensor) -> Tensor:
    """Unit columns of (4, N) (zero columns stay zero). Sum of squares: torch.norm over dim 0 is slow."""
    return v / (v * v).sum(0).sqrt().clamp_min(torch.finfo(v.dtype).tiny)


def _flip(v: Tensor, negative: Tensor) -> Tensor:
    """Negate the columns of ``v`` (4, N) where ``negative`` (N,) is True."""
    return v * (1.0 - 2.0 * negative.to(v.dtype))


def _max_diagonal_column(a: Tensor) -> Tensor:
    """Column of (4, 4, N) with the largest diagonal entry (first on ties), as (4, N)."""
    dg = [a[i, i] for i in range(4)]
    # One-hot selection with explicit tie-breaking; argmax over a leading dim is slow on CPU.
    is0 = (dg[0] >= dg[1]) & (dg[0] >= dg[2]) & (dg[0] >= dg[3])
    is1 = ~is0 & (dg[1] >= dg[2]) & (dg[1] >= dg[3])
    is2 = ~is0 & ~is1 & (dg[2] >= dg[3])
    is3 = ~(is0 | is1 | is2)
    return _matvec4(a, torch.stack([is0, is1, is2, is3]).to(a.dtype))


# ----------------------------------------------------------------------------------------------
# The null-vector solver with its analytic backward. Internally everything is entry-major:
# the rows b are (R, 4, N), vectors (4, N), 4x4 matrices (4, 4, N).


def _tolerances(dtype: torch.dtype) -> dict[str, float]:
    eps = torch.finfo(dtype).eps
    return {
        # Iterations stop once the unit iterate moves less than this (rounding floor ~eps*cond).
        "step": 64.0 * eps,
        # ... and the result counts as converged below this.
        "converged": eps**0.5,
        # lambda_3 of the equilibrated normal matrix (whose largest eigenvalue is in [1, 4])
        # below this means a 2-dimensional (near) null space: the point is not determined.
        # e3/e2 lies within [lambda_3 / 6, 4 lambda_3] when lambda_4 <= lambda_3.
        "rank": eps ** (2.0 / 3.0),
        # |z_4| / |z| in the equilibrated coordinates (~ camera distance / point distance)
        # below this means a point at infinity.
        "infinity": eps**0.5,
    }


def _equilibrated_normal_matrix(b: Tensor) -> tuple[Tensor, Tensor]:
    """Column scaling ``d`` (4, N) and ``Mt = D b^T b D`` (4, 4, N) for rows (R, 4, N)."""
    col_norm = b.square().sum(0).sqrt()
    # A zero column stays zero (the rank test catches what that implies).
    d = torch.nan_to_num(col_norm.reciprocal(), posinf=1.0)
    bt = b * d.unsqueeze(0)
    # The 10 distinct entries, by diagonals (offset k): less traffic than all 16 products.
    upper = torch.cat([(bt[:, : 4 - k] * bt[:, k:]).sum(0) for k in range(4)], dim=0)
    return d, upper.index_select(0, _symmetric_index(upper.device)).view(4, 4, -1)


@functools.lru_cache(maxsize=16)
def _symmetric_index(device: torch.device) -> Tensor:
    # Positions of entry (i, j) in the diagonal-by-diagonal upper triangle: 0-3 the diagonal,
    # 4-6 offset 1, 7-8 offset 2, 9 offset 3.
    return torch.tensor([0, 4, 7, 9, 4, 1, 5, 8, 7, 5, 2, 6, 9, 8, 6, 3], device=device)


def _rank_ok(mt: Tensor, adj: Tensor, tol: float) -> Tensor:
    # e2 and e3, the 2nd and 3rd elementary symmetric functions of the eigenvalues, from the
    # traces of Mt, Mt^2 and adj(Mt); e3 / e2 ~ lambda_3 (see _tolerances).
    tr = mt.diagonal(dim1=0, dim2=1).sum(-1)
    e2 = 0.5 * (tr * tr - mt.square().sum((0, 1)))
    e3 = adj.diagonal(dim1=0, dim2=1).sum(-1)
    return e3 > tol * e2


def _null_vector_eig(
    b: Tensor, max_inverse_steps: int = 8, max_squarings: int = 12
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Unit ``y`` (4, N) minimising ``|b y|`` for rows ``b`` (R, 4, N), without autograd.

    Returns ``y``, ``ok`` (N,) and, for the backward, ``d`` (4, N) and ``Mt`` (4, 4, N).
    """
    tol = _tolerances(b.dtype)
    d, mt = _equilibrated_normal_matrix(b)
    adj = _adjugate4(mt)
    rank_ok = _rank_ok(mt, adj, tol["rank"])
    # Inverse iteration on b^T b for y = D z is z <- Mt^{-1} D^2 z, and adj(Mt) is Mt^{-1} up to
    # the positive factor det(Mt), finite even when Mt is singular (noiseless data).
    t = adj * d.square().unsqueeze(0)
    z = _normalize(_max_diagonal_column(adj))

    def advance(mat: Tensor, z_old: Tensor) -> tuple[Tensor, Tensor]:
        z_new = _normalize(_matvec4(mat, z_old))
        # An eigenvector's sign is arbitrary: measure the step up to sign.
        z_new = _flip(z_new, (z_new * z_old).sum(0) < 0)
        return z_new, (z_new - z_old).square().sum(0).sqrt()

    # Iterate only the entries still moving; each step multiplies the error by lambda_4/lambda_3.
    idx = rank_ok.nonzero().squeeze(-1)
    step = torch.zeros_like(z[0])
    t_a, z_a = t.index_select(2, idx), z.index_select(1, idx)
    for _ in range(max_inverse_steps):
        if idx.numel() == 0:
            break
        z_a, step_a = advance(t_a, z_a)
        z, step = z.index_copy(1, idx, z_a), step.index_copy(0, idx, step_a)
        moving = step_a > tol["step"]
        if not bool(moving.all()):
            keep = moving.nonzero().squeeze(-1)
            idx, t_a, z_a = idx[keep], t_a.index_select(2, keep), z_a.index_select(1, keep)
    if idx.numel() > 0:
        # The few slow entries (lambda_4 / lambda_3 near 1): square their iteration matrix
        # repeatedly, doubling the number of effective steps each time.
        for _ in range(max_squarings):
            t_a = _matmul4(t_a, t_a)
            t_a = t_a / t_a.abs().amax((0, 1), keepdim=True).clamp_min(torch.finfo(b.dtype).tiny)
            z_a, step_a = advance(t_a, z_a)
            if not bool((step_a > tol["step"]).any()):
                break
        z, step = z.index_copy(1, idx, z_a), step.index_copy(0, idx, step_a)
    z = _flip(z, z[3] < 0)  # deterministic sign: positive homogeneous coordinate
    ok = rank_ok & (z[3] > tol["infinity"]) & (step < tol["converged"]) & torch.isfinite(z).all(0)
    return _normalize(d * z), ok, d, mt


def _null_vector_svd(b: Tensor) -> tuple[Tensor, Tensor]:
    """Same problem through ``torch.linalg.svd`` (autograd-native). (R, 4, N) -> y (4, N), ok."""
    tol = _tolerances(b.dtype)
    a = b.permute(2, 0, 1)
    if a.shape[-2] < 4:
        # Zero rows change nothing but give the thin SVD all four right singular vectors.
        a = torch.cat([a, a.new_zeros(a.shape[0], 4 - a.shape[-2], 4)], dim=-2)
    # A global scale per system changes neither the solution nor the gradient; it keeps the
    # float32 singular values away from overflow.
    scale = a.detach().abs().amax((-2, -1), keepdim=True)
    scale = torch.where(scale > 0, scale, torch.ones_like(scale))
    y = torch.linalg.svd(a / scale, full_matrices=False).Vh[..., -1, :].mT
    y = _flip(y, y[3] < 0)
    with torch.no_grad():
        d, mt = _equilibrated_normal_matrix(b)
        z = _normalize(y / d)
        ok = _rank_ok(mt, _adjugate4(mt), tol["rank"]) & (z[3] > tol["infinity"]) & torch.isfinite(y).all(0)
    return y, ok


class _NullVector(torch.autograd.Function):
    """``y = argmin_{|y|=1} |b y|``, ``y[3] >= 0``, for rows (R, 4, N); returns ``(y, ok)``."""

    @staticmethod
    def forward(ctx, b: Tensor):
        y, ok, d, mt = _null_vector_eig(b)
        ctx.save_for_backward(b, y, ok, d, mt)
        ctx.mark_non_differentiable(ok)
        return y, ok

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_y: Tensor, _grad_ok):
        b, y, ok, d, mt = ctx.saved_tensors
        # For a simple eigenvalue lambda of M = b^T b with unit eigenvector y:
        # dy = -(M - lambda I)^+ dM y. With p = (M - lambda I)^+ g (p orthogonal to y) this gives
        # dL/db = -((b p) y^T + (b y) p^T). p is found in the equilibrated coordinates, where
        # M - lambda I = D^{-1} (Mt - lambda D^2) D^{-1} is well conditioned apart from its null
        # vector z = D^{-1} y, which the rank-one term below fills in.
        r = (b * y.unsqueeze(0)).sum(1)  # (R, N) residuals b y
        lam = r.square().sum(0)
        zn = _normalize(y / d)
        g_perp = grad_y - (grad_y * y).sum(0) * y
        k = mt + zn.unsqueeze(1) * zn.unsqueeze(0)
        k = k - torch.diag_embed((lam * d.square()).mT).permute(1, 2, 0)
        q = _solve4(k, d * g_perp)
        dy = d * y
        q = q - (q * dy).sum(0) / (zn * dy).sum(0) * zn
        p = d * q
        bp = (b * p.unsqueeze(0)).sum(1)
        grad_b = -(bp.unsqueeze(1) * y.unsqueeze(0) + r.unsqueeze(1) * p.unsqueeze(0))
        # Degenerate systems have no derivative; their outputs are masked anyway.
        good = ok & torch.isfinite(grad_b).all(0).all(0)
        return torch.nan_to_num(grad_b, 0.0, 0.0, 0.0) * good.to(grad_b.dtype)


# ----------------------------------------------------------------------------------------------
# Public API.


def _check_points_proj(points_2d: Tensor, proj: Tensor) -> None:
    if not isinstance(points_2d, Tensor) or points_2d.ndim < 2 or points_2d.shape[-1] != 2:
        raise ValueError(
            f"points_2d must have shape (..., V, 2), got {tuple(getattr(points_2d, 'shape', ()))}"
        )
    if not isinstance(proj, Tensor) or proj.ndim < 3 or proj.shape[-2:] != (3, 4):
        raise ValueError(f"proj must have shape (..., V, 3, 4), got {tuple(getattr(proj, 'shape', ()))}")
    if not (points_2d.is_floating_point() and proj.is_floating_point()):
        raise ValueError("points_2d and proj must be floating point tensors")


def _batch_shape(points_2d: Tensor, proj: Tensor, *others: tuple[str, Tensor | None]) -> torch.Size:
    shapes = {"points_2d": points_2d.shape[:-1], "proj": proj.shape[:-2]}
    for name, t in others:
        if t is not None:
            if not isinstance(t, Tensor) or t.ndim < 1:
                raise ValueError(f"{name} must be a tensor of shape (..., V)")
            shapes[name] = t.shape
    try:
        return torch.broadcast_shapes(*shapes.values())
    except RuntimeError as exc:
        desc = ", ".join(f"{k} {tuple(v)}" for k, v in shapes.items())
        raise ValueError(f"shapes do not broadcast to a common (..., V): {desc}") from exc


def _lead(t: Tensor, ndim: int) -> Tensor:
    """Prepend singleton dims up to ``ndim`` (so that moving trailing dims keeps batch dims aligned)."""
    return t.reshape((1,) * (ndim - t.ndim) + tuple(t.shape))


def _default_compute_dtype(*tensors: Tensor) -> torch.dtype:
    dtype = torch.result_type(*tensors) if len(tensors) > 1 else tensors[0].dtype
    # Half precision cannot hold pixel * millimetre products; work in float32 at least.
    return torch.promote_types(dtype, torch.float32)


def triangulate_dlt(
    points_2d: Tensor,
    proj: Tensor,
    weights: Tensor | None = None,
    view_mask: Tensor | None = None,
    *,
    compute_dtype: torch.dtype | None = None,
    solver: str = "eig",
) -> Triangulation:
    """Confidence-weighted linear (DLT) triangulation, the paper's algebraic triangulation.

    Args:
        points_2d: (..., V, 2) pixel coordinates (x = column, y = row) in the images of ``proj``.
        proj: (..., V, 3, 4) projection matrices; leading dims broadcast against ``points_2d``
            (e.g. points (B, J, V, 2) with proj (B, 1, V, 3, 4)).
        weights: (..., V) per-view weights multiplying both rows of a view (Eq. 4 of the paper).
            ``None`` means all ones. Zero-weight views do not count as usable views.
        view_mask: (..., V) bool, ``False`` marks views to ignore (their values may be NaN).
        compute_dtype: dtype of the internal computation (default: the inputs' dtype, at least
            float32); the result has the inputs' dtype.
        solver: ``"eig"`` (default, see the module docstring) or ``"svd"`` (``torch.linalg.svd``).

    Returns:
        :class:`Triangulation` with ``points`` (..., 3) (NaN where invalid) and ``valid`` (...).
        ``...`` is the broadcast of all leading dims.
    """
    _check_points_proj(points_2d, proj)
    if solver not in DLT_SOLVERS:
        raise ValueError(f"solver must be one of {DLT_SOLVERS}, got {solver!r}")
    batch = _batch_shape(points_2d, proj, ("weights", weights), ("view_mask", view_mask))
    out_dtype = torch.result_type(points_2d, proj)
    if weights is not None:
        if not weights.is_floating_point():
            raise ValueError("weights must be a floating point tensor")
        out_dtype = torch.promote_types(out_dtype, weights.dtype)
    dtype = compute_dtype if compute_dtype is not None else torch.promote_types(out_dtype, torch.float32)
    if not dtype.is_floating_point:
        raise ValueError(f"compute_dtype must be a floating point dtype, got {dtype}")
    if view_mask is not None and view_mask.dtype != torch.bool:
        raise ValueError(f"view_mask must be a bool tensor, got {view_mask.dtype}")

    x = points_2d.to(dtype)
    p = proj.to(dtype)
    # A sum is finite iff its terms are (no overflow at pixel / projection magnitudes); cheaper
    # than isfinite(...).all(-1) over tiny trailing dims.
    usable = torch.isfinite(x.sum(-1)) & torch.isfinite(p.sum((-2, -1)))
    if weights is not None:
        w = weights.to(dtype)
        usable = usable & torch.isfinite(w) & (w != 0)
    if view_mask is not None:
        usable = usable & view_mask
    usable = usable.expand(batch)
    # Unusable views may hold NaN/inf: zero them with nan_to_num (its gradient there is 0) and a
    # multiplicative mask rather than torch.where, which is ~20x slower per element on CPU.
    x, p = torch.nan_to_num(x, 0.0, 0.0, 0.0), torch.nan_to_num(p, 0.0, 0.0, 0.0)
    row_scale = usable.to(dtype)
    if weights is not None:
        row_scale = row_scale * torch.nan_to_num(w, 0.0, 0.0, 0.0)

    num_views = batch[-1]
    # Rows are built entry-major, (V, 2, 4, ...), for the solver (see _adjugate4).
    xm = _lead(x, len(batch) + 1).movedim((-2, -1), (0, 1)).contiguous().unsqueeze(2)  # (V, 2, 1, ...)
    pm = _lead(p, len(batch) + 2).movedim((-3, -2, -1), (0, 1, 2))  # (V, 3, 4, ...)
    rows = (xm * pm[:, 2:3] - pm[:, :2]) * row_scale.movedim(-1, 0).unsqueeze(1).unsqueeze(1)
    b = rows.expand(num_views, 2, 4, *batch[:-1]).reshape(2 * num_views, 4, -1)

    if solver == "eig":
        y, ok = _NullVector.apply(b)
    else:
        y, ok = _null_vector_svd(b)
    ok = ok & (usable.reshape(-1, num_views).sum(-1) >= 2)
    # Double where: the division must not see y[3] ~ 0 of invalid entries even in the backward.
    w_h = torch.where(ok, y[3], torch.ones_like(y[3]))
    pts = y[:3] / w_h
    ok = ok & torch.isfinite(pts).all(0)
    # + sqrt(-1) = NaN exactly where invalid, + 0 elsewhere (cheaper than a broadcast where).
    pts = (pts + (ok.to(dtype) - 1.0).sqrt()).mT
    return Triangulation(pts.reshape(*batch[:-1], 3).to(out_dtype), ok.reshape(batch[:-1]))


def _reprojection(points_3d: Tensor, points_2d: Tensor, proj: Tensor) -> tuple[Tensor, Tensor]:
    uv, depth = project_points(proj, points_3d.unsqueeze(-2), return_depth=True)
    return (uv - points_2d).norm(dim=-1), depth


def reprojection_errors(points_3d: Tensor, points_2d: Tensor, proj: Tensor) -> Tensor:
    """Pixel distances between the projections of ``points_3d`` and ``points_2d`` in every view.

    Args:
        points_3d: (..., 3) world points.
        points_2d: (..., V, 2) observed pixels.
        proj: (..., V, 3, 4) projection matrices (broadcast against the others).

    Returns:
        (..., V) Euclidean pixel errors (NaN where an input is NaN). Points behind a camera are
        projected like any other point (the error is purely algebraic there).
    """
    if points_3d.ndim < 1 or points_3d.shape[-1] != 3:
        raise ValueError(f"points_3d must have shape (..., 3), got {tuple(points_3d.shape)}")
    _check_points_proj(points_2d, proj)
    return _reprojection(points_3d, points_2d, proj)[0]


def _huber(e: Tensor, delta: float) -> Tensor:
    return torch.where(e <= delta, 0.5 * e * e, delta * (e - 0.5 * delta))


def _huber_refine(
    points: Tensor, x: Tensor, p: Tensor, mask: Tensor, delta: float, iterations: int
) -> Tensor:
    """Levenberg-Marquardt on sum_v huber(|pi_v(X) - x_v|) over the ``mask`` views.

    points (N, 3), x (N, V, 2), p (N, V, 3, 4), mask (N, V) bool.
    """
    m = mask.to(points.dtype)
    zero = torch.zeros((), dtype=points.dtype, device=points.device)

    def cost(pts: Tensor) -> Tensor:
        e, _ = _reprojection(pts, x, p)
        return torch.where(mask, _huber(e, delta), zero).sum(-1)

    eye = torch.eye(3, dtype=points.dtype, device=points.device)
    damping = torch.full_like(points[:, 0], 1e-3)
    current = cost(points)
    for _ in range(iterations):
        h = (to_homogeneous(points).unsqueeze(-2).unsqueeze(-2) * p).sum(-1)  # (N, V, 3)
        uv = h[..., :2] / h[..., 2:]
        r = torch.where(mask.unsqueeze(-1), uv - x, zero)
        # d(uv)/dX = (P[:2, :3] - uv P[2, :3]) / h_2
        jac = (p[..., :2, :3] - uv.unsqueeze(-1) * p[..., 2:3, :3]) / h[..., 2:].unsqueeze(-1)
        jac = torch.where(mask.unsqueeze(-1).unsqueeze(-1), jac, zero)
        e = r.norm(dim=-1)
        # Gauss-Newton on rho(|r|): the residual-space Hessian of the Huber loss is I inside delta
        # and (delta / e) (I - r r^T / e^2) outside. Plain IRLS, (delta / e) I, overestimates the
        # radial curvature there and converges only linearly.
        outside = e > delta
        a = torch.where(outside, delta / e.clamp_min(1e-12), torch.ones_like(e)) * m
        r_hat = r / e.clamp_min(1e-12).unsqueeze(-1)
        jr = (jac * r_hat.unsqueeze(-1)).sum(-2)  # (N, V, 3) J^T r_hat
        jw = jac * a.unsqueeze(-1).unsqueeze(-1)
        radial = (a * outside.to(a.dtype)).unsqueeze(-1) * jr
        hess = torch.einsum("nvki,nvkj->nij", jw, jac) - torch.einsum("nvi,nvj->nij", radial, jr)
        grad = torch.einsum("nvki,nvk->ni", jw, r)
        diag = hess.diagonal(dim1=-2, dim2=-1).clamp_min(0)
        lm = hess + damping.view(-1, 1, 1) * (torch.diag_embed(diag) + 1e-9 * eye)
        step, info = torch.linalg.solve_ex(lm, -grad)
        step = torch.where((info == 0).unsqueeze(-1) & torch.isfinite(step), step, zero)
        candidate = points + step
        new = cost(candidate)
        better = torch.isfinite(new) & (new <= current)
        points = torch.where(better.unsqueeze(-1), candidate, points)
        current = torch.where(better, new, current)
        damping = torch.where(better, damping * 0.3, damping * 10.0).clamp(1e-9, 1e9)
    return points


def _view_pairs(num_views: int, max_hypotheses: int | None, generator, device) -> Tensor:
    pairs = torch.tensor(list(itertools.combinations(range(num_views), 2)), dtype=torch.long).view(-1, 2)
    if max_hypotheses is not None and pairs.shape[0] > max_hypotheses:
        pick = torch.randperm(pairs.shape[0], generator=generator)[:max_hypotheses]
        pairs = pairs[pick]
    return pairs.to(device)


def triangulate_ransac(
    points_2d: Tensor,
    proj: Tensor,
    view_mask: Tensor | None = None,
    *,
    inlier_threshold_px: float = 15.0,
    huber_delta_px: float = 5.0,
    refine_iterations: int = 10,
    max_hypotheses: int | None = None,
    generator: torch.Generator | None = None,
) -> RansacTriangulation:
    """The paper's RANSAC + Huber triangulation baseline, vectorised over joints and batch.

    1. Hypotheses: DLT from view pairs, all pairs, or a random subset of ``max_hypotheses``
       pairs (drawn once with ``generator``, shared by all entries) when there are more.
    2. Score: number of inlier views (reprojection error < ``inlier_threshold_px`` and in front
       of the camera); ties go to the smaller total inlier error.
    3. DLT on the best hypothesis' inliers, then ``refine_iterations`` Levenberg-Marquardt /
       IRLS steps minimising the Huber loss (``huber_delta_px``) of the inliers' pixel errors.

    Args:
        points_2d: (..., V, 2) pixels; proj: (..., V, 3, 4); view_mask: (..., V) bool or None.

    Returns:
        :class:`RansacTriangulation`: ``points`` (..., 3) (NaN where invalid), ``inliers``
        (..., V) bool, ``valid`` (...) bool (at least two inliers and a valid DLT).
        Gradients flow to the inlier views only (through the unrolled refinement).
    """
    _check_points_proj(points_2d, proj)
    if inlier_threshold_px <= 0 or huber_delta_px <= 0:
        raise ValueError("inlier_threshold_px and huber_delta_px must be positive")
    if refine_iterations < 0:
        raise ValueError(f"refine_iterations must be >= 0, got {refine_iterations}")
    if max_hypotheses is not None and max_hypotheses < 1:
        raise ValueError(f"max_hypotheses must be >= 1 or None, got {max_hypotheses}")
    if view_mask is not None and view_mask.dtype != torch.bool:
        raise ValueError(f"view_mask must be a bool tensor, got {view_mask.dtype}")
    batch = _batch_shape(points_2d, proj, ("view_mask", view_mask))
    out_dtype = torch.result_type(points_2d, proj)
    dtype = _default_compute_dtype(points_2d, proj)
    num_views = batch[-1]
    x = points_2d.to(dtype).expand(*batch, 2).reshape(-1, num_views, 2)
    p = proj.to(dtype).expand(*batch, 3, 4).reshape(-1, num_views, 3, 4)
    usable = torch.isfinite(x).all(-1) & torch.isfinite(p).flatten(-2).all(-1)
    if view_mask is not None:
        usable = usable & view_mask.expand(batch).reshape(-1, num_views)

    if num_views < 2:
        n = x.shape[0]
        nan = torch.full((n, 3), float("nan"), dtype=out_dtype, device=x.device)
        return RansacTriangulation(
            nan.reshape(*batch[:-1], 3),
            torch.zeros(batch, dtype=torch.bool, device=x.device),
            torch.zeros(batch[:-1], dtype=torch.bool, device=x.device),
        )

    pairs = _view_pairs(num_views, max_hypotheses, generator, x.device)  # (H, 2)
    hyp = triangulate_dlt(x[:, pairs], p[:, pairs], view_mask=usable[:, pairs])  # (N, H, 3)
    hyp_pts = torch.where(hyp.valid.unsqueeze(-1), hyp.points, torch.zeros_like(hyp.points))
    err, depth = _reprojection(hyp_pts, x.unsqueeze(1), p.unsqueeze(1))  # (N, H, V)
    inl = (err < inlier_threshold_px) & (depth > 0) & usable.unsqueeze(1) & hyp.valid.unsqueeze(-1)
    count = inl.sum(-1).to(dtype)
    total = torch.where(inl, err, torch.zeros_like(err)).sum(-1)
    # Lexicographic (count, -total): total < threshold * V, so the fraction never flips a count.
    key = count - total / (inlier_threshold_px * num_views + 1.0)
    key = torch.where(hyp.valid, key, torch.full_like(key, -float("inf")))
    best = key.argmax(-1)
    inliers = inl.gather(1, best.view(-1, 1, 1).expand(-1, 1, num_views)).squeeze(1)

    init = triangulate_dlt(x, p, view_mask=inliers)
    start = torch.where(init.valid.unsqueeze(-1), init.points, torch.zeros_like(init.points))
    refined = _huber_refine(start, x, p, inliers, huber_delta_px, refine_iterations)
    valid = init.valid & (inliers.sum(-1) >= 2) & torch.isfinite(refined).all(-1)
    refined = torch.where(valid.unsqueeze(-1), refined, torch.full_like(refined, float("nan")))
    inliers = inliers & valid.unsqueeze(-1)
    return RansacTriangulation(
        refined.reshape(*batch[:-1], 3).to(out_dtype),
        inliers.reshape(batch),
        valid.reshape(batch[:-1]),
    )
