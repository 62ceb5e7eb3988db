"""Inference time of the model presets for one multi-view frame (``python -m lt_core.benchmarks.models``).

Times one frame (batch 1, ``views`` crops) per stage (backbone, unprojection + aggregation, V2V,
the rest: soft-argmax, DLT, 3D soft-argmax) in float32 and under bfloat16 autocast, and the
keypoint difference between the two in the preset's unit. The bf16 rows are skipped (and the
output says so) on CPUs without bf16 units, where emulated bf16 is many times slower than fp32
and the paper preset would take minutes per frame; ``--dtypes fp32 bf16`` forces them. Stages
are timed with forward hooks on the model's own submodules, so the numbers are those of the real
forward pass.

Weights are random unless ``--weights`` is given (output layers scaled so that heatmaps are
peaked, see ``_sharpen_random_heads``): timings do not depend on them, but the bf16-vs-fp32
difference of a random network only indicates the order of magnitude.

    python -m lt_core.benchmarks.models                 # live presets
    python -m lt_core.benchmarks.models --paper         # + paper_h36m_vol_softmax (seconds per frame)
    python -m lt_core.benchmarks.models --presets tiny_alg live_vol_softmax --threads 2
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Sequence

import torch

from lt_core.models import build_model, fuse_batch_norms, get_config, load_weights
from lt_core.precision import autocast, cpu_has_bf16

DTYPES = ("fp32", "bf16")
BF16_SKIPPED = "bf16 skipped: this CPU has no bf16 units (emulated bf16 is many times slower)"

LIVE_PRESETS = (
    "live_alg",
    "live_alg_noconf",
    "live_ransac",
    "live_vol_softmax",
    "live_vol_sum",
    "live_vol_conf",
)
PAPER_PRESETS = ("paper_h36m_vol_softmax",)


def synthetic_rig(
    batch: int,
    views: int,
    image_size: tuple[int, int],
    *,
    distance: float = 4000.0,
    height: float = 1000.0,
    focal_scale: float = 1.5,
    dtype: torch.dtype = torch.float32,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Cameras on a circle looking at a person, with crops centred on the person.

    Returns ``proj`` (batch, views, 3, 4) for crops of ``image_size`` (H, W) and ``pelvis``
    (batch, 3), world z up, millimetres. The focal length is ``focal_scale * W`` pixels (with the
    defaults a 2 m person spans about 3/4 of a square crop), cameras at ``distance`` from the
    pelvis, evenly spread in azimuth with a random offset per sample, slightly above it.
    """
    H, W = image_size
    g = generator
    pelvis = torch.zeros(batch, 3, dtype=torch.float64)
    pelvis[:, :2] = (torch.rand(batch, 2, generator=g, dtype=torch.float64) - 0.5) * 1000.0
    pelvis[:, 2] = height
    azimuth = (
        torch.arange(views, dtype=torch.float64) * (2 * math.pi / views)
        + torch.rand(batch, 1, generator=g, dtype=torch.float64) * 2 * math.pi
    )  # (B, V)
    centre = pelvis[:, None] + torch.stack(
        [distance * torch.cos(azimuth), distance * torch.sin(azimuth), torch.full_like(azimuth, 500.0)],
        dim=-1,
    )
    forward = pelvis[:, None] - centre
    forward = forward / forward.norm(dim=-1, keepdim=True)
    up = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand_as(forward)
    right = torch.linalg.cross(-up, forward)  # camera axes: x image right, y image down, z forward
    right = right / right.norm(dim=-1, keepdim=True)
    down = torch.linalg.cross(forward, right)
    R = torch.stack([right, down, forward], dim=-2)  # (B, V, 3, 3) world -> camera rows
    t = -(R @ centre.unsqueeze(-1))
    f = focal_scale * W
    K = torch.tensor([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]], dtype=torch.float64)
    proj = K @ torch.cat([R, t], dim=-1)
    return proj.to(dtype), pelvis.to(dtype)


class _StageTimer:
    """Forward hooks recording when named submodules start and end (perf_counter seconds)."""

    def __init__(self, model: torch.nn.Module, names: Sequence[str]):
        self.marks: dict[str, float] = {}
        self._handles = []
        for name in names:
            module = getattr(model, name, None)
            if module is None:
                continue
            self._handles.append(module.register_forward_pre_hook(self._mark(name + ".start")))
            self._handles.append(module.register_forward_hook(self._mark(name + ".end")))

    def _mark(self, key: str):
        def hook(*_):
            self.marks[key] = time.perf_counter()

        return hook

    def span(self, start: str, end: str) -> float:
        return self.marks[end] - self.marks[start] if start in self.marks and end in self.marks else 0.0

    def close(self) -> None:
        for h in self._handles:
            h.remove()


@torch.no_grad()
def _sharpen_random_heads(model: torch.nn.Module, run) -> None:
    """Scale a random net's output layers so its heatmaps are peaked like a trained net's.

    Freshly initialised heads give near-constant heatmaps, whose soft-argmax sits at the centre
    whatever the precision, which would report a bf16 error of zero. Scaling the 2D logits to a
    spread of ~0.1 (x100 in the soft-argmax) and the 3D logits to ~3 gives sharp, input-dependent
    maxima, so the bf16-vs-fp32 difference says something about rounding.
    """
    out = run()
    model.backbone.final_layer.weight.mul_(0.1 / out.heatmaps.std().clamp_min(1e-12))
    model.backbone.final_layer.bias.zero_()
    volume_net = getattr(model, "volume_net", None)
    if volume_net is not None:
        logits = {}
        handle = volume_net.register_forward_hook(lambda m, i, o: logits.setdefault("v", o))
        run()
        handle.remove()
        volume_net.output_layer.weight.mul_(3.0 / logits["v"].std().clamp_min(1e-12))
        volume_net.output_layer.bias.zero_()


def benchmark_preset(
    name: str,
    *,
    views: int = 4,
    repeats: int = 5,
    warmup: int = 1,
    threads: int | None = 2,
    weights: str | None = None,
    dtypes: Sequence[str] = ("fp32", "bf16"),
    seed: int = 0,
    **overrides,
) -> list[dict]:
    """Time one ``views``-view frame of preset ``name``; one row per dtype ("fp32", "bf16").

    Row keys: preset, dtype, views, image (HxW), repeats; ``<stage>_ms`` (median over
    ``repeats``) and ``<stage>_best_ms`` (fastest repeat; on a shared machine the closest to an
    unloaded one) for the stages backbone, unproject (unprojection + aggregation), v2v, other
    (soft-argmax, DLT, 3D soft-argmax, glue) and total; cpu_ms (median process CPU time of a
    frame, all threads together; busy-waiting threads count too); fps (from the median total);
    max_diff and mean_diff (bf16 rows: keypoint difference to fp32 in ``unit`` over joints valid
    in both; 0 for fp32); heatmap_rel_error (relative L2 difference of the heatmaps to fp32);
    unit. ``overrides`` change the preset's config fields (to try variants before making them
    presets).
    """
    config = get_config(name, **overrides)
    old_threads = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        model = build_model(config).eval()
        g = torch.Generator().manual_seed(seed)
        H, W = config.image_size
        proj, pelvis = synthetic_rig(1, views, (H, W), generator=g)
        images = torch.randn(1, views, 3, H, W, generator=g)

        def run():
            return model(images, proj, pelvis=pelvis)  # only a net with a cube reads the pelvis

        if weights:
            load_weights(model, weights)
        else:
            _sharpen_random_heads(model, run)
        # Timed as the pipeline runs it: batch norms folded into the convolutions.
        model = fuse_batch_norms(model)

        timer = _StageTimer(model, ("backbone", "process_features", "volume_net"))
        rows, reference = [], None
        try:
            for dtype in dtypes:
                if dtype not in DTYPES:
                    raise ValueError(f"dtypes must be among {DTYPES}, got {dtype!r}")
                stages = {k: [] for k in ("backbone", "unproject", "v2v", "other", "total", "cpu")}
                with torch.inference_mode(), autocast(dtype, "cpu"):
                    for i in range(warmup + repeats):
                        timer.marks.clear()
                        cpu_start, start = time.process_time(), time.perf_counter()
                        out = run()
                        total, cpu = time.perf_counter() - start, time.process_time() - cpu_start
                        if i < warmup:
                            continue
                        stages["total"].append(total)
                        stages["cpu"].append(cpu)
                        stages["backbone"].append(timer.span("backbone.start", "backbone.end"))
                        stages["unproject"].append(timer.span("process_features.end", "volume_net.start"))
                        stages["v2v"].append(timer.span("volume_net.start", "volume_net.end"))
                        stages["other"].append(
                            total - stages["backbone"][-1] - stages["unproject"][-1] - stages["v2v"][-1]
                        )
                keypoints, heatmaps = out.keypoints_3d.float(), out.heatmaps.float()
                if reference is None:
                    reference = (keypoints, heatmaps, out.valid)
                ref_keypoints, ref_heatmaps, ref_valid = reference
                both = out.valid & ref_valid  # RANSAC of random heatmaps leaves joints invalid
                diff = (keypoints - ref_keypoints).norm(dim=-1)[both]
                heatmap_error = float((heatmaps - ref_heatmaps).norm() / ref_heatmaps.norm().clamp_min(1e-12))
                ms = {k: 1000 * statistics.median(v) for k, v in stages.items()}
                best = {k: 1000 * min(v) for k, v in stages.items()}
                rows.append(
                    {
                        "preset": name,
                        "dtype": dtype,
                        "views": views,
                        "image": f"{H}x{W}",
                        "repeats": repeats,
                        **{
                            f"{k}_ms": ms[k]
                            for k in ("backbone", "unproject", "v2v", "other", "total", "cpu")
                        },
                        **{
                            f"{k}_best_ms": best[k]
                            for k in ("backbone", "unproject", "v2v", "other", "total")
                        },
                        "fps": 1000.0 / ms["total"],
                        "max_diff": float(diff.max()) if diff.numel() else float("nan"),
                        "mean_diff": float(diff.mean()) if diff.numel() else float("nan"),
                        "heatmap_rel_error": heatmap_error,
                        "unit": config.unit,
                    }
                )
        finally:
            timer.close()
        return rows
    finally:
        torch.set_num_threads(old_threads)


def default_dtypes() -> tuple[tuple[str, ...], str | None]:
    """(dtypes to time, a note to print or None): bf16 only where this CPU computes it natively."""
    if cpu_has_bf16():
        return DTYPES, None
    return ("fp32",), BF16_SKIPPED


def reference_backbone_ms(threads: int | None = 2, repeats: int = 20) -> float:
    """Fastest of ``repeats`` 4-view passes of ResNet-18 + 3x128-ch deconvs at 128x128.

    The project's design notes measured 31 ms for this on an idle 2-core machine here: printing it
    next to a table tells how loaded the machine was while the table was measured.
    """
    from lt_core.models import PoseResNet

    old_threads = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        net = PoseResNet(18, deconv_channels=128).eval()
        x = torch.randn(4, 3, 128, 128)
        times = []
        with torch.inference_mode():
            net(x)
            for _ in range(repeats):
                start = time.perf_counter()
                net(x)
                times.append(time.perf_counter() - start)
        return 1000 * min(times)
    finally:
        torch.set_num_threads(old_threads)


def markdown_table(rows: list[dict]) -> str:
    """Stage times are the fastest of the repeats (see :func:`benchmark_preset`)."""
    head = (
        "| preset | dtype | views | input | backbone ms | unproject ms | V2V ms | other ms | total ms (best) "
        "| total ms (median) | fps (median) | bf16-fp32 max / mean | heatmap rel. err |"
    )
    lines = [head, "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['preset']} | {r['dtype']} | {r['views']} | {r['image']} | {r['backbone_best_ms']:.1f} | "
            f"{r['unproject_best_ms']:.1f} | {r['v2v_best_ms']:.1f} | {r['other_best_ms']:.1f} | "
            f"{r['total_best_ms']:.1f} | {r['total_ms']:.1f} | {r['fps']:.1f} | "
            f"{r['max_diff']:.2f} / {r['mean_diff']:.2f} {r['unit']} | {r['heatmap_rel_error']:.1e} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=list(LIVE_PRESETS), help="presets to time")
    parser.add_argument("--paper", action="store_true", help=f"also time {', '.join(PAPER_PRESETS)}")
    parser.add_argument("--views", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--weights", default=None, help="checkpoint to load (all presets must fit it)")
    parser.add_argument(
        "--dtypes",
        nargs="+",
        choices=DTYPES,
        default=None,
        help="precisions to time (default: fp32, and bf16 where this CPU has bf16 units)",
    )
    args = parser.parse_args(argv)
    presets = list(args.presets) + (list(PAPER_PRESETS) if args.paper else [])
    dtypes, note = (tuple(args.dtypes), None) if args.dtypes else default_dtypes()
    rows = []
    for name in presets:
        repeats = 2 if name.startswith("paper_") else args.repeats
        rows += benchmark_preset(
            name, views=args.views, repeats=repeats, threads=args.threads, weights=args.weights, dtypes=dtypes
        )
    reference = reference_backbone_ms(args.threads)
    print(
        f"torch {torch.__version__}, {args.threads} thread(s), batch 1, {args.views} views, "
        + (f"weights {args.weights}" if args.weights else "random weights")
        + f"; load check: reference backbone {reference:.1f} ms (31 ms on an idle machine)"
    )
    if note:
        print(note)
    print(markdown_table(rows))


if __name__ == "__main__":
    main()
