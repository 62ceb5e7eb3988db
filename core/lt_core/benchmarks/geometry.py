"""Throughput of the batched geometry against per-item Python loops
(``python -m lt_core.benchmarks.geometry``).

- ``bench_dlt``: :func:`lt_core.geometry.triangulate_dlt` on ``frames x joints`` triangulations
  in one call, against a loop calling ``torch.linalg.svd`` on each joint's (2V, 4) matrix (the
  published implementation loops like that). The loop is timed on a subset and extrapolated.
- ``bench_unprojection``: :func:`lt_core.geometry.unproject_features` for all views in one
  ``grid_sample`` call against one call per view.

Timings are the best of ``repeats`` runs (the machine may be shared); every row says what it
measured. The workload is synthetic but Human3.6M-like: four cameras ~4.5 m from the subject,
millimetres, 2 px of detection noise.
"""

from __future__ import annotations

import argparse
import math
import time

import torch

from lt_core.geometry import cube_coordinates, triangulate_dlt, unproject_features
from lt_core.skeleton import NUM_JOINTS


def _best_time(fn, repeats: int) -> float:
    fn()  # warm-up (allocator, lazy init)
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _rig(views: int, generator: torch.Generator, dtype=torch.float64) -> torch.Tensor:
    """(V, 3, 4) projection matrices of cameras on a circle, looking at (0, 0, 900) mm."""
    mats = []
    for a in (torch.arange(views, dtype=torch.float64) * 2 * math.pi / views + 0.3).tolist():
        c = torch.tensor([4500 * math.cos(a), 4500 * math.sin(a), 1500.0], dtype=torch.float64)
        target = torch.tensor([0.0, 0.0, 900.0], dtype=torch.float64)
        z = target + torch.randn(3, generator=generator, dtype=torch.float64) * 50 - c
        z = z / z.norm()
        x = torch.linalg.cross(z, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        x = x / x.norm()
        r = torch.stack([x, torch.linalg.cross(z, x), z])
        k = torch.tensor([[1150.0, 0, 500], [0, 1150.0, 500], [0, 0, 1]], dtype=torch.float64)
        mats.append(k @ torch.cat([r, (-r @ c)[:, None]], 1))
    return torch.stack(mats).to(dtype)


def _dlt_problem(frames: int, joints: int, views: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    proj = _rig(views, g)  # (V, 3, 4)
    points = torch.randn(frames, joints, 3, generator=g, dtype=torch.float64) * 400
    points = points + torch.tensor([0.0, 0.0, 900.0], dtype=torch.float64)
    hom = torch.cat([points, torch.ones_like(points[..., :1])], -1)
    h = torch.einsum("vij,fnj->fnvi", proj, hom)
    obs = (
        h[..., :2] / h[..., 2:]
        + torch.randn(frames, joints, views, 2, generator=g, dtype=torch.float64) * 2.0
    )
    weights = torch.rand(frames, joints, views, generator=g, dtype=torch.float64) + 0.1
    return obs, proj.expand(frames, 1, views, 3, 4), weights


def _dlt_loop(obs: torch.Tensor, proj: torch.Tensor) -> torch.Tensor:
    """Per-joint reference: build (2V, 4), torch.linalg.svd, dehomogenise. obs (N, V, 2), proj (V, 3, 4)."""
    out = []
    for n in range(obs.shape[0]):
        x = obs[n]
        a = torch.cat([x[:, :1] * proj[:, 2] - proj[:, 0], x[:, 1:] * proj[:, 2] - proj[:, 1]], dim=0)
        y = torch.linalg.svd(a).Vh[-1]
        out.append(y[:3] / y[3])
    return torch.stack(out)


def bench_dlt(
    frames: int = 1000,
    joints: int = NUM_JOINTS,
    views: int = 4,
    repeats: int = 5,
    loop_subset: int = 1000,
    dtype: torch.dtype = torch.float32,
) -> list[dict]:
    """Batched DLT vs a per-joint loop; rows for time, throughput, speed-up and accuracy."""
    obs64, proj64, w64 = _dlt_problem(frames, joints, views)
    obs, proj, w = obs64.to(dtype), proj64.to(dtype), w64.to(dtype)
    n = frames * joints
    ref = triangulate_dlt(obs64, proj64, solver="svd").points  # float64 SVD: the reference
    threads = torch.get_num_threads()
    tag = f"{frames}x{joints} joints, {views} views, {str(dtype).replace('torch.', '')}, {threads} threads"
    rows = []

    subset = min(loop_subset, n)
    flat_obs = obs.reshape(-1, views, 2)[:subset]
    t_loop_subset = _best_time(lambda: _dlt_loop(flat_obs, proj[0, 0]), max(1, repeats // 2))
    t_loop = t_loop_subset * n / subset
    rows.append(
        {
            "name": "dlt per-joint loop (torch.linalg.svd)",
            "value": t_loop * 1e3,
            "unit": "ms",
            "notes": f"{tag}; timed on {subset} joints, extrapolated x{n / subset:.0f}",
        }
    )
    rows.append(
        {
            "name": "dlt per-joint loop throughput",
            "value": n / t_loop,
            "unit": "triangulations/s",
            "notes": tag,
        }
    )

    variants = [
        ("dlt batched, eig solver (default)", dict()),
        ("dlt batched, eig solver, weighted", dict(weights=w)),
        ("dlt batched, eig solver, compute float64", dict(compute_dtype=torch.float64)),
        ("dlt batched, svd solver", dict(solver="svd")),
    ]
    for name, kwargs in variants:
        result = triangulate_dlt(obs, proj, **kwargs)
        err_ref = ref if "weights" not in kwargs else triangulate_dlt(obs64, proj64, w64, solver="svd").points
        err = (result.points.double() - err_ref).norm(dim=-1).max().item()
        t = _best_time(lambda kwargs=kwargs: triangulate_dlt(obs, proj, **kwargs), repeats)
        rows.append(
            {
                "name": name,
                "value": t * 1e3,
                "unit": "ms",
                "notes": f"{tag}; {n / t:,.0f} triangulations/s; {t_loop / t:.0f}x the loop; "
                f"max |diff| to float64 SVD {err:.1e} mm",
            }
        )
        if name.endswith("(default)"):
            t_default = t
    rows.append(
        {
            "name": "dlt batched throughput (default)",
            "value": n / t_default,
            "unit": "triangulations/s",
            "notes": tag,
        }
    )
    rows.append(
        {"name": "dlt speed-up vs loop (default)", "value": t_loop / t_default, "unit": "x", "notes": tag}
    )

    obs_g, w_g = obs.clone().requires_grad_(), w.clone().requires_grad_()

    def forward_backward():
        pts = triangulate_dlt(obs_g, proj, w_g).points
        pts.sum().backward()

    t_fb = _best_time(forward_backward, repeats)
    rows.append(
        {
            "name": "dlt batched forward+backward (weighted)",
            "value": t_fb * 1e3,
            "unit": "ms",
            "notes": f"{tag}; gradients w.r.t. points and weights",
        }
    )
    return rows


def bench_unprojection(
    views: int = 4,
    K: int = 32,
    h: int = 96,
    D: int = 64,
    batch: int = 1,
    repeats: int = 3,
    dtype: torch.dtype = torch.float32,
) -> list[dict]:
    """One grid_sample call for all views vs one call per view."""
    g = torch.Generator().manual_seed(0)
    proj = _rig(views, g).to(dtype)
    # Heatmap-resolution cameras (384 px crops -> h px maps) of the same rig.
    scale = torch.diag(torch.tensor([h / 1000.0, h / 1000.0, 1.0], dtype=dtype))
    proj = (scale @ proj).expand(batch, views, 3, 4).contiguous()
    feats = torch.randn(batch, views, K, h, h, generator=g).to(dtype)
    centre = torch.tensor([[0.0, 0.0, 900.0]], dtype=dtype).expand(batch, 3)
    coords = cube_coordinates(centre, 2500.0, D)
    threads = torch.get_num_threads()
    tag = (
        f"B={batch}, V={views}, K={K}, {h}x{h} maps, {D}^3 voxels, "
        f"{str(dtype).replace('torch.', '')}, {threads} threads"
    )

    def batched():
        return unproject_features(feats, proj, coords)

    def per_view():
        return torch.cat(
            [unproject_features(feats[:, v : v + 1], proj[:, v : v + 1], coords) for v in range(views)], 1
        )

    assert torch.allclose(batched(), per_view())
    t_b = _best_time(batched, repeats)
    t_l = _best_time(per_view, repeats)
    voxels = batch * views * D**3
    return [
        {"name": "unprojection per-view loop", "value": t_l * 1e3, "unit": "ms", "notes": tag},
        {
            "name": "unprojection batched (one grid_sample)",
            "value": t_b * 1e3,
            "unit": "ms",
            "notes": f"{tag}; {voxels / t_b / 1e6:.1f} M voxel-views/s",
        },
        {"name": "unprojection speed-up vs loop", "value": t_l / t_b, "unit": "x", "notes": tag},
    ]


def markdown_table(rows: list[dict]) -> str:
    lines = ["| benchmark | value | unit | notes |", "|---|---:|---|---|"]
    for r in rows:
        value = r["value"]
        text = f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.3g}"
        lines.append(f"| {r['name']} | {text} | {r['unit']} | {r['notes']} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--joints", type=int, default=NUM_JOINTS)
    parser.add_argument("--views", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--loop-subset", type=int, default=1000)
    parser.add_argument("--float64", action="store_true", help="benchmark float64 inputs")
    parser.add_argument("--skip-unprojection", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    dtype = torch.float64 if args.float64 else torch.float32
    rows = bench_dlt(args.frames, args.joints, args.views, args.repeats, args.loop_subset, dtype)
    if not args.skip_unprojection:
        rows += bench_unprojection(views=args.views, repeats=max(1, args.repeats // 2), dtype=dtype)
    print(markdown_table(rows))


if __name__ == "__main__":
    main()
