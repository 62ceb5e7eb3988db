"""BlazePose models, torch conversion vs the TFLite interpreter (``python -m lt_core.benchmarks.blazepose``).

Times the landmark model (batch 1 to 4: the pipeline calls it once per set on one crop per view,
so a batch is a rig of that many cameras) and the detector (batch 1 and 4: the pipeline runs it on
every view's letterboxed frame in one call when tracking is lost) on the same random [0, 1]
inputs, torch (fp32, channels_last memory: the 2D stage's module, which builds only the outputs
the pipeline reads, as the pipeline runs it, its graph compiled by oneDNN Graph, then the same
eager, each convolution's activation or residual add fused into its own oneDNN call; the whole
graph compiled, and eager) and LiteRT (XNNPACK, the whole graph, which it runs at batch 1: batch
B is B invocations), both with ``--threads`` threads. Each torch column is a module of its own,
called at its shape before the timing: its first call (eager) and its second (which compiles it:
a trace, a freeze, three runs, a check) are reported apart, in seconds.
Prints a Markdown table of the median and the minimum wall-clock time per call, and the
load average (the figures are only comparable on a quiet machine), and the share of zero weights
in each model's 1x1 convolutions: the detector's are stored sparse in its file (DENSIFY), and
XNNPACK runs such convolutions as sparse products, skipping them; torch multiplies them densely.
Last, the detector's 1x1 convolutions at batch 1, each on the input it gets, dense (as the
fused module runs them: oneDNN) against torch's sparse CSR product (``torch.addmm`` with the
weight as CSR, its input as a (Cin, H*W) matrix, the layout change not timed): whether torch
could skip the zeros.
Needs ``ai-edge-litert`` (tools/requirements-dev.txt) for the LiteRT column.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings

import numpy as np
import torch

from lt_core.models.blazepose import (
    TWO_D_STAGE_OUTPUTS,
    blazepose_weights_path,
    load_pose_detector,
    load_pose_landmarker,
)


def _time(fn, repeats: int, warmup: int = 3) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts) * 1e3, min(ts) * 1e3


def pointwise_zero_fraction(module: torch.nn.Module) -> float:
    """The share of exact zeros among the weights of ``module``'s 1x1 convolutions (those stored
    as (Cout, Cin) matrices or (Cout, Cin, 1, 1) filters)."""
    zeros = total = 0
    for p in module.parameters():
        if p.dim() == 2 or (p.dim() == 4 and p.shape[2:] == (1, 1) and p.shape[1] > 1):
            zeros += int((p == 0).sum())
            total += p.numel()
    return zeros / total if total else 0.0


_ONE_BY_ONE = ([0, 0], [1, 1], [1, 1], 1)  # a 1x1 convolution's padding, stride, dilation, groups


def pointwise_dense_vs_csr(module: torch.nn.Module, x: torch.Tensor, repeats: int) -> tuple[float, float]:
    """Median ms of all of ``module``'s 1x1 convolutions (unfused ``_PointwiseConv`` modules) on
    the inputs they get for ``x`` (batch 1), summed: (dense, as the 2D stage runs them: one oneDNN
    call each, CSR)."""
    from lt_core.models.tflite import _fused_conv, _PointwiseConv

    inputs = []
    hooks = [
        m.register_forward_pre_hook(lambda m, args: inputs.append((m, args[0])))
        for m in module.modules()
        if isinstance(m, _PointwiseConv)
    ]
    with torch.inference_mode():
        module(x)
    for h in hooks:
        h.remove()
    dense = csr = 0.0
    with torch.inference_mode(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "sparse CSR support is in beta"
        for m, inp in inputs:
            weight, bias = m.weight.to_sparse_csr(), m.bias.reshape(-1, 1)
            matrix = inp[0].reshape(inp.shape[1], -1).contiguous()  # (Cin, H*W)
            dense += _time(lambda m=m, inp=inp: _fused_conv(inp, m.weight, m.bias, *_ONE_BY_ONE), repeats)[0]
            csr += _time(lambda w=weight, b=bias, x=matrix: torch.addmm(b, w, x), repeats)[0]
    return dense, csr


def _litert_runner(path, threads: int, x: np.ndarray):
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError:
        return None
    it = Interpreter(model_path=str(path), num_threads=threads)
    it.allocate_tensors()
    inp = it.get_input_details()[0]["index"]
    outs = [o["index"] for o in it.get_output_details()]

    def run():
        for item in x:
            it.set_tensor(inp, item[None])
            it.invoke()
            for o in outs:
                it.get_tensor(o)

    return run


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--landmark-batches", type=int, nargs="+", default=[1, 2, 3, 4], metavar="B")
    parser.add_argument("--detector-batches", type=int, nargs="+", default=[1, 4], metavar="B")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    landmark = ("landmark (pose_landmark_full)", "pose_landmark_full", load_pose_landmarker, 256)
    # The 2D stage's outputs (None: the detector's, all of them) for its first column.
    detector = ("detector (pose_detection)", "pose_detection", load_pose_detector, 224)
    cases = [(*landmark, b, 1.0, 0.0, TWO_D_STAGE_OUTPUTS) for b in args.landmark_batches] + [
        (*detector, b, 2.0, -1.0, None) for b in args.detector_batches
    ]
    print(
        f"threads {args.threads}, torch {torch.__version__}, load average {os.getloadavg()[0]:.1f} (1 min)\n"
    )
    variants = (  # (label, the 2D stage's outputs only, compiled by oneDNN Graph)
        ("torch, 2D stage", True, True),
        ("torch, 2D stage, eager", True, False),
        ("torch, whole graph", False, True),
        ("torch, whole, eager", False, False),
    )
    columns = " | ".join(v[0] for v in variants)
    print(
        f"| model | batch | LiteRT ms (median / min) | {columns} | 2D stage / LiteRT | eager / LiteRT "
        "| whole / LiteRT | compiling s |"
    )
    print("|---" * (len(variants) + 7) + "|")
    for label, name, loader, size, batch, scale, offset, stage_outputs in cases:
        x = rng.random((batch, size, size, 3), dtype=np.float32)
        lite = _litert_runner(blazepose_weights_path(name), args.threads, x * scale + offset)
        lite_t = _time(lite, args.repeats) if lite else None
        xt = torch.from_numpy(x).permute(0, 3, 1, 2).contiguous()
        row, compiling = [], []
        for _, stage, compiled in variants:
            outputs = {"outputs": stage_outputs} if stage and stage_outputs else {}
            m = loader(onednn_graph=compiled, **outputs)
            with torch.inference_mode():
                m(xt)  # eager, as every shape's first call
                if compiled:
                    t = time.perf_counter()
                    m(xt)
                    compiling.append(time.perf_counter() - t)
                    if not m.onednn_graph.compiled:
                        raise RuntimeError(f"{label}: not compiled ({m.onednn_graph.disabled})")
                row.append(_time(lambda m=m, xt=xt: m(xt), args.repeats))
        lite_s = f"{lite_t[0]:.1f} / {lite_t[1]:.1f}" if lite_t else "n/a"
        ratios = " | ".join(f"{row[i][0] / lite_t[0]:.2f}" if lite_t else "n/a" for i in (0, 1, 2))
        cells = " | ".join(f"{r[0]:.1f} / {r[1]:.1f}" for r in row)
        compile_s = " / ".join(f"{c:.1f}" for c in compiling)
        print(f"| {label} | {batch} | {lite_s} | {cells} | {ratios} | {compile_s} |")
    print(f"\nload average after: {os.getloadavg()[0]:.1f}")
    for name, loader in (
        ("pose_landmark_full", load_pose_landmarker),
        ("pose_detection", load_pose_detector),
    ):
        share = pointwise_zero_fraction(loader(fuse=False, onednn_graph=False))
        print(f"{name}: {100 * share:.0f} % of its 1x1 convolution weights are zero")
    plain = load_pose_detector(fuse=False, onednn_graph=False)  # the hooks see each 1x1 layer
    dense, csr = pointwise_dense_vs_csr(plain, torch.rand(1, 3, 224, 224), args.repeats)
    print(f"pose_detection, its 1x1 convolutions at batch 1: dense {dense:.1f} ms, CSR {csr:.1f} ms")


if __name__ == "__main__":
    main()
