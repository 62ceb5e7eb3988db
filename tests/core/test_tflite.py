"""lt_core.models.tflite against the TFLite interpreter (LiteRT) on MediaPipe's BlazePose models.

Parity, measured here (CPU, torch 2.13, ai-edge-litert 2.4.1): fp32 outputs agree with LiteRT to
``max|torch - litert| <= rtol * max(max|litert|, 1)`` per output tensor, rtol = FP32_RTOL = 1e-4
(reached: <= 3.5e-5, mostly ~3e-6) except the landmark model's segmentation logits ``Identity_2``
(|x| up to ~1.7e3, decoder at full resolution), rtol = 1e-3 (reached: up to 3.5e-4). Both CPU
paths are held to them: the eager graph and the graph compiled by oneDNN Graph (reached on
2026-12-22: <= 3.1e-5 eager, <= 2.8e-5 compiled; segmentation 2.0e-4 / 5.2e-4).
bf16 autocast is checked on the detector's first 40 operators (bf16 is emulated on AVX2-only CPUs,
the whole models take 10-30 s per image there) within BF16_RTOL = 0.05 of the fp32 module.

The models come from ``make setup`` (tools/fetch_blazepose.py); the tests skip without them.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
import torch

from lt_core.models.blazepose import (
    BLAZEPOSE_FILES,
    blazepose_weights_path,
    load_pose_detector,
    load_pose_landmarker,
)
from lt_core.models.tflite import (
    TFLiteError,
    UnsupportedTFLiteError,
    build_tflite_module,
    densify,
    read_tflite,
)

FP32_RTOL = 1e-4
FP32_RTOL_PER_OUTPUT = {"pose_landmark_full": {"Identity_2": 1e-3}}
BF16_RTOL = 0.05


def _path(name):
    try:
        return blazepose_weights_path(name)
    except FileNotFoundError as e:
        pytest.skip(str(e))


@pytest.fixture(scope="module")
def litert():
    return pytest.importorskip("ai_edge_litert.interpreter")


def _run_litert(litert, path, x_nhwc: np.ndarray) -> dict[str, np.ndarray]:
    """LiteRT outputs for each batch item (the graphs have batch 1), stacked, 4D ones NCHW."""
    it = litert.Interpreter(model_path=str(path), num_threads=1)
    it.allocate_tensors()
    inp = it.get_input_details()[0]["index"]
    per_item = []
    for x in x_nhwc:
        it.set_tensor(inp, np.ascontiguousarray(x[None], np.float32))
        it.invoke()
        per_item.append({o["name"]: it.get_tensor(o["index"]).copy() for o in it.get_output_details()})
    out = {k: np.concatenate([p[k] for p in per_item]) for k in per_item[0]}
    return {k: v.transpose(0, 3, 1, 2) if v.ndim == 4 else v for k, v in out.items()}


def figure_crop(size: int, seed: int = 0) -> np.ndarray:
    """A real-looking person crop drawn here: RGB float32 (size, size, 3) in [0, 1].

    Shaded background with texture, a clothed stick figure (head, torso, arms and legs in two
    colours), blurred like a camera image.
    """
    rng = np.random.default_rng(seed)
    s = 256
    yy, xx = np.mgrid[0:s, 0:s] / s
    img = np.stack([0.55 + 0.2 * yy, 0.5 + 0.1 * xx, 0.45 - 0.15 * yy], -1)
    img += rng.normal(0, 0.03, (s // 8, s // 8, 3)).repeat(8, 0).repeat(8, 1)
    img = (np.clip(img, 0, 1) * 255).astype(np.uint8).copy()
    skin, shirt, trousers = (205, 160, 130), (40, 80, 170), (50, 50, 60)
    joints = {"neck": (128, 70), "pelvis": (128, 145), "lsh": (105, 75), "rsh": (151, 75),
              "lel": (92, 110), "rel": (168, 105), "lwr": (88, 140), "rwr": (180, 80),
              "lhip": (115, 148), "rhip": (141, 148), "lkn": (112, 195), "rkn": (148, 195),
              "lan": (110, 240), "ran": (152, 240)}  # fmt: skip
    cv2.ellipse(img, (128, 108), (26, 42), 0, 0, 360, shirt, -1)
    limbs = [("lsh", "lel", shirt, 13), ("rsh", "rel", shirt, 13), ("lel", "lwr", skin, 10),
             ("rel", "rwr", skin, 10), ("lhip", "lkn", trousers, 16), ("rhip", "rkn", trousers, 16),
             ("lkn", "lan", trousers, 14), ("rkn", "ran", trousers, 14)]  # fmt: skip
    for a, b, col, w in limbs:
        cv2.line(img, joints[a], joints[b], col, w, cv2.LINE_AA)
    cv2.circle(img, (128, 48), 17, skin, -1, cv2.LINE_AA)
    cv2.circle(img, (121, 45), 2, (30, 30, 30), -1)
    cv2.circle(img, (135, 45), 2, (30, 30, 30), -1)
    img = cv2.GaussianBlur(img, (3, 3), 0.8)
    if size != s:
        img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
    return img.astype(np.float32) / 255.0


def _inputs(kind: str, size: int, batch: int = 1) -> np.ndarray:
    if kind == "figure":
        return np.stack([figure_crop(size, seed=i) for i in range(batch)])
    return np.random.default_rng(7).random((batch, size, size, 3), dtype=np.float32)


MODELS = {
    # name: (loader, input size, graph input = scale * [0, 1] + offset)
    "pose_landmark_full": (load_pose_landmarker, 256, 1.0, 0.0),
    "pose_detection": (load_pose_detector, 224, 2.0, -1.0),
}


@pytest.fixture(scope="module")
def modules():
    return {name: loader(_path(name)) for name, (loader, *_rest) in MODELS.items()}


def _check_close(out: dict, ref: dict, rtol: float, what: str, per_output=None) -> dict[str, float]:
    assert list(out) == list(ref), f"{what}: output names {list(out)} != {list(ref)}"
    errs = {}
    for k, r in ref.items():
        t = out[k].float().numpy()
        assert t.shape == r.shape, f"{what} {k}: shape {t.shape} != {r.shape}"
        assert np.isfinite(t).all()
        errs[k] = float(np.abs(t - r).max() / max(np.abs(r).max(), 1.0))
    bad = {k: e for k, e in errs.items() if e > (per_output or {}).get(k, rtol)}
    assert not bad, f"{what}: relative errors above {rtol}: {bad} (all: {errs})"
    return errs


@pytest.mark.parametrize("kind", ["figure", "random"])
@pytest.mark.parametrize("name", list(MODELS))
def test_fp32_matches_litert(litert, name, kind):
    """Both CPU fp32 paths: the eager graph (a shape's first call), then the graph compiled by
    oneDNN Graph (from its second call)."""
    loader, size, scale, offset = MODELS[name]
    module = loader(_path(name))
    x = _inputs(kind, size)
    ref = _run_litert(litert, _path(name), x * scale + offset)
    xt = torch.from_numpy(x).permute(0, 3, 1, 2).contiguous()
    with torch.inference_mode():
        eager = module(xt)
        assert not module.onednn_graph.compiled
        compiled = module(xt)
        assert len(module.onednn_graph.compiled) == 1
    errors = {}
    for path, out in (("eager", eager), ("oneDNN Graph", compiled)):
        what = f"{name} / {kind} / {path}"
        errors[path] = _check_close(out, ref, FP32_RTOL, what, FP32_RTOL_PER_OUTPUT.get(name))
    print(errors)  # the figures in the module docstring (pytest -s)


def test_landmarks_on_the_figure_are_a_pose(modules):
    """Sanity of the conversion beyond parity: the model sees a person in the drawn crop."""
    x = torch.from_numpy(_inputs("figure", 256)).permute(0, 3, 1, 2)
    with torch.inference_mode():
        out = modules["pose_landmark_full"](x)
    assert out["Identity_1"].item() > 0.5  # pose flag
    lm = out["Identity"].reshape(39, 5)[:33]
    assert (lm[:, :2] > 0).all() and (lm[:, :2] < 256).all()
    assert lm[0, 1] < lm[27, 1] and lm[0, 1] < lm[28, 1]  # nose above the ankles


def test_batch_of_different_crops(litert, modules):
    """Batch 3 (one crop per view) equals LiteRT item by item; every output has batch 3."""
    x = np.concatenate([_inputs("figure", 256, 2), _inputs("random", 256)])
    ref = _run_litert(litert, _path("pose_landmark_full"), x)
    m = modules["pose_landmark_full"]
    with torch.inference_mode():
        out = m(torch.from_numpy(x).permute(0, 3, 1, 2).contiguous())
    assert {k: tuple(v.shape) for k, v in out.items()} == {
        "Identity": (3, 195), "Identity_1": (3, 1), "Identity_2": (3, 1, 256, 256),
        "Identity_3": (3, 39, 64, 64), "Identity_4": (3, 117),
    }  # fmt: skip
    _check_close(out, ref, FP32_RTOL, "landmarks, batch 3", FP32_RTOL_PER_OUTPUT["pose_landmark_full"])


def test_selected_outputs_only_build_what_feeds_them(litert, modules):
    """The 2D stage's outputs alone: the same values as the whole graph's (and LiteRT's), without
    the segmentation decoder's operators and weights; asking for an output the graph lacks is an
    error naming the outputs it has."""
    from lt_core.models.blazepose import LANDMARK_OUTPUTS, TWO_D_STAGE_OUTPUTS

    whole = modules["pose_landmark_full"]
    part = load_pose_landmarker(_path("pose_landmark_full"), outputs=TWO_D_STAGE_OUTPUTS)
    names = [LANDMARK_OUTPUTS[k] for k in TWO_D_STAGE_OUTPUTS]
    assert part.output_names == tuple(names) == ("Identity", "Identity_1", "Identity_3")
    assert set(part.output_shapes) == set(names)
    n_params = [sum(p.numel() for p in m.parameters()) for m in (part, whole)]
    n_nodes = [len(m.net.graph.nodes) for m in (part, whole)]
    assert n_params[0] < n_params[1] and n_nodes[0] < 0.9 * n_nodes[1], (n_params, n_nodes)
    x = np.concatenate([_inputs("figure", 256, 2), _inputs("random", 256)])
    xt = torch.from_numpy(x).permute(0, 3, 1, 2).contiguous()
    with torch.inference_mode():
        a, b = part(xt), whole(xt)
    assert list(a) == names
    # Not bit-equal: each graph is compiled by oneDNN Graph into its own partitions.
    _check_close(a, {k: b[k].numpy() for k in a}, FP32_RTOL, "2D stage outputs against the whole graph's")
    ref = _run_litert(litert, _path("pose_landmark_full"), x)
    _check_close(a, {k: ref[k] for k in a}, FP32_RTOL, "landmarks, 2D stage outputs")
    with pytest.raises(ValueError, match=r"segmentaton.*some of \['landmarks'"):
        load_pose_landmarker(_path("pose_landmark_full"), outputs=("landmarks", "segmentaton"))
    graph = read_tflite(_path("pose_landmark_full"))
    with pytest.raises(ValueError, match=r"\['Identity_9'\] must be some of the graph's outputs \['Ident"):
        build_tflite_module(graph, outputs=["Identity_9"])
    with pytest.raises(ValueError, match="must be some"):
        build_tflite_module(graph, outputs=[])
    with pytest.raises(TypeError, match="string"):
        build_tflite_module(graph, outputs="Identity")


def test_contiguous_memory_format_same_outputs(modules):
    from lt_core.models.blazepose import load_pose_detector

    nchw = load_pose_detector(_path("pose_detection"), memory_format=torch.contiguous_format)
    x = torch.from_numpy(_inputs("figure", 224)).permute(0, 3, 1, 2)
    with torch.inference_mode():
        a, b = modules["pose_detection"](x), nchw(x)
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("name", MODELS)
def test_fused_epilogues_match_the_plain_ops_and_keep_the_weights(name):
    """Each convolution with its activation or residual add in one oneDNN call (the default) gives
    the plain ops' outputs, with the same parameters; the plain fallback of the fused nodes
    (here: autograd on) gives them too."""
    from lt_core.models.tflite import _fused_conv, _relu6, load_tflite

    loader, size, scale, offset = MODELS[name]
    fused = loader(_path(name), onednn_graph=False)  # the eager graph, as outside oneDNN Graph's reach
    plain = load_tflite(_path(name), input_scale=scale, input_offset=offset, fuse=False, onednn_graph=False)
    nodes = [n for n in fused.net.graph.nodes if n.op == "call_function" and n.target is _fused_conv]
    activations = [n.args[7] for n in nodes]
    residual = [n for n in nodes if n.args[8] is not None]
    assert len(nodes) == sum(1 for n in plain.net.graph.nodes if n.op == "call_module" and "conv" in n.target)
    assert activations.count("RELU6") > 10 and len(residual) > 5, (activations, len(residual))
    # No activation left on a convolution that took none: each went into its convolution's call.
    alone = {n for n in nodes if not n.args[7] and n.args[8] is None}
    assert not any(n.target is _relu6 and n.args[0] in alone for n in fused.net.graph.nodes)
    assert list(fused.state_dict()) == list(plain.state_dict())
    x = torch.from_numpy(_inputs("figure", size, batch=2)).permute(0, 3, 1, 2)
    with torch.inference_mode():
        a, b = fused(x), plain(x)
    per_output = FP32_RTOL_PER_OUTPUT.get(name, {})
    _check_close(a, {k: v.numpy() for k, v in b.items()}, FP32_RTOL, f"{name} fused", per_output)
    xg = x[:1].clone().requires_grad_(True)  # autograd: the plain ops inside the fused nodes
    fallback = fused(xg)
    _check_close({k: v.detach() for k, v in fallback.items()}, {k: v[:1].numpy() for k, v in b.items()},
                 FP32_RTOL, f"{name} fallback", per_output)  # fmt: skip


def test_packed_weights_follow_the_parameters_and_the_input_shape():
    """The fused convolutions keep their weights in oneDNN's layout between calls; changing a
    parameter in place, loading a state_dict or another batch size must not serve stale weights."""
    from lt_core.models.tflite import _PACKED_WEIGHTS, load_tflite

    path = _path("pose_detection")
    fused = load_pose_detector(path, onednn_graph=False)
    plain = load_tflite(path, input_scale=2.0, input_offset=-1.0, fuse=False, onednn_graph=False)
    x = torch.from_numpy(_inputs("figure", 224, batch=2)).permute(0, 3, 1, 2)

    def check(what, xs=x):
        with torch.inference_mode():
            a, b = fused(xs), plain(xs)
        _check_close(a, {k: v.numpy() for k, v in b.items()}, FP32_RTOL, what)

    check("first call")
    assert sum(1 for p in fused.parameters() if p in _PACKED_WEIGHTS) > 10
    check("batch 1", x[:1])
    filters = [n for n, p in fused.named_parameters() if n.endswith("weight") and p.shape[0] > 16]
    with torch.no_grad():
        for m in (fused, plain):
            for name in filters[:3]:
                m.get_parameter(name).mul_(-1.5)
    check("filters changed in place")
    state = {k: torch.flip(v, [0]) if k in filters else v.clone() for k, v in plain.state_dict().items()}
    for m in (fused, plain):
        m.load_state_dict(state)
    check("a state_dict loaded")


def test_onednn_graph_compiles_recurring_shapes_and_never_serves_stale_weights():
    """CPU fp32 inference runs the graph compiled by oneDNN Graph (the default) from a shape's
    second call, for up to two shapes, with the eager graph's outputs; other shapes, autocast and
    autograd take the eager graph; changed weights, or a compiled graph that fails its check
    against the eager one, warn and leave the module eager; a copy starts with nothing compiled."""
    import copy

    from lt_core.models.tflite import OneDNNGraphCache

    path = _path("pose_detection")
    compiled = load_pose_detector(path)
    eager = load_pose_detector(path, onednn_graph=False)
    cache = compiled.onednn_graph
    x = torch.from_numpy(_inputs("figure", 224, batch=2)).permute(0, 3, 1, 2)

    def check(what, xs=x, entries=None):
        with torch.inference_mode():
            a, b = compiled(xs), eager(xs)
        _check_close(a, {k: v.numpy() for k, v in b.items()}, FP32_RTOL, what)
        if entries is not None:
            assert len(cache.compiled) == entries, (what, list(cache.compiled))

    check("first call: eager", entries=0)
    check("second call: compiled", entries=1)
    check("compiled again", entries=1)
    check("batch 1, first call", x[:1], entries=1)
    check("batch 1, compiled", x[:1], entries=2)
    assert len(copy.deepcopy(compiled).onednn_graph.compiled) == 0
    for _ in range(3):
        check("a third shape: eager", torch.cat([x, x]), entries=2)
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        assert not cache.applies(compiled.net, x)
    xg = x[:1].clone().requires_grad_(True)
    assert not cache.applies(compiled.net, xg) and cache.applies(compiled.net, xg.detach())
    filters = [n for n, p in compiled.named_parameters() if n.endswith("weight") and p.shape[0] > 16]
    with torch.no_grad():
        for m in (compiled, eager):
            m.get_parameter(filters[0]).mul_(-1.5)
    with pytest.warns(RuntimeWarning, match="weights changed after the graph was compiled"):
        check("filters changed in place")
    assert cache.disabled and not cache.applies(compiled.net, x)
    state = {k: torch.flip(v, [0]) if k in filters else v.clone() for k, v in eager.state_dict().items()}
    for m in (compiled, eager):
        m.load_state_dict(state)
    check("a state_dict loaded: eager")
    # Parameters replaced by new objects (assign=True), not edited: caught by the load hook.
    fresh = load_pose_detector(path)
    with torch.inference_mode():
        fresh(x), fresh(x)
    assert len(fresh.onednn_graph.compiled) == 1
    fresh.load_state_dict(state, assign=True)
    with pytest.warns(RuntimeWarning, match="weights changed after the graph was compiled"):
        with torch.inference_mode():
            got = fresh(x)
    _check_close(got, {k: v.numpy() for k, v in eager(x).items()}, FP32_RTOL, "assigned state_dict")
    # Every check fails at rtol < 0: the warning, then the eager graph for good.
    compiled.onednn_graph = failing = OneDNNGraphCache(compile_after=1, rtol=-1.0)
    with pytest.warns(RuntimeWarning, match="compilation failed.*differ from the eager graph"):
        check("check failed")
    assert failing.disabled and not failing.compiled and not failing.applies(compiled.net, x)
    check("eager after the failure")


def _truncated_graph(graph, n_ops: int):
    """The graph's first ``n_ops`` operators, with their last output as the graph's output."""
    return dataclasses.replace(graph, ops=graph.ops[:n_ops], outputs=[graph.ops[n_ops - 1].outputs[0]])


def test_bf16_autocast_within_bound():
    graph = read_tflite(_path("pose_detection"))
    n = next(i for i, op in enumerate(graph.ops) if i >= 40 and op.name in ("CONV_2D", "ADD"))
    m = build_tflite_module(_truncated_graph(graph, n + 1), input_scale=2.0, input_offset=-1.0)
    x = torch.from_numpy(_inputs("figure", 224)).permute(0, 3, 1, 2)
    with torch.inference_mode():
        ref = next(iter(m(x).values()))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = next(iter(m(x).values()))
    assert low.dtype == torch.bfloat16
    err = float((low.float() - ref).abs().max() / ref.abs().max().clamp(min=1.0))
    assert err < BF16_RTOL, err


# --- errors ----------------------------------------------------------------------------------
def test_corrupt_and_truncated_files(tmp_path):
    data = _path("pose_detection").read_bytes()
    cases = {
        "truncated.tflite": data[: len(data) // 2],
        "header_only.tflite": data[:64],
        "tiny.tflite": data[:10],
        "garbage.tflite": np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes(),
        "bad_identifier.tflite": data[:4] + b"XXXX" + data[8:],
        "scrambled.tflite": data[:8] + np.random.default_rng(1).integers(0, 256, 2000, np.uint8).tobytes()
        + data[2008:],
    }  # fmt: skip
    for fname, content in cases.items():
        p = tmp_path / fname
        p.write_bytes(content)
        with pytest.raises(TFLiteError, match=fname):
            build_tflite_module(read_tflite(p))
    with pytest.raises(TFLiteError, match="cannot read"):
        read_tflite(tmp_path / "missing.tflite")


def test_unsupported_op_and_options_are_named():
    graph = read_tflite(_path("pose_landmark_full"))
    i = next(k for k, op in enumerate(graph.ops) if op.name == "LOGISTIC")
    out_name = graph.tensors[graph.ops[i].outputs[0]].name

    def mutated(k, **changes):
        ops = list(graph.ops)
        ops[k] = dataclasses.replace(ops[k], **changes)
        return dataclasses.replace(graph, ops=ops)

    with pytest.raises(UnsupportedTFLiteError, match=rf"HARD_SWISH.*'{out_name}'.*not supported"):
        build_tflite_module(mutated(i, name="HARD_SWISH"))
    c = next(k for k, op in enumerate(graph.ops) if op.name == "CONV_2D")
    with pytest.raises(UnsupportedTFLiteError, match="fused activation SIGN_BIT"):
        build_tflite_module(mutated(c, options={**graph.ops[c].options, "activation": "SIGN_BIT"}))
    r = next(k for k, op in enumerate(graph.ops) if op.name == "RESIZE_BILINEAR")
    with pytest.raises(UnsupportedTFLiteError, match="RESIZE_BILINEAR.*legacy sampling"):
        build_tflite_module(mutated(r, options={"align_corners": False, "half_pixel_centers": False}))
    d = next(k for k, op in enumerate(graph.ops) if op.name == "DEQUANTIZE")
    t = graph.tensors[graph.ops[d].inputs[0]]
    tensors = list(graph.tensors)
    tensors[t.index] = dataclasses.replace(t, dtype="INT8", data=t.data.astype(np.int8), quantized=True)
    with pytest.raises(UnsupportedTFLiteError, match="DEQUANTIZE of INT8"):
        build_tflite_module(dataclasses.replace(graph, tensors=tensors))


def test_wrong_input_shape(modules):
    with pytest.raises(ValueError, match=r"expected input \(B, 3, 256, 256\)"):
        modules["pose_landmark_full"](torch.zeros(1, 3, 224, 224))


def test_weights_path_tells_to_run_setup(tmp_path, monkeypatch):
    monkeypatch.setenv("LT_BLAZEPOSE_DIR", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="make setup"):
        blazepose_weights_path("pose_landmark_full")
    assert set(BLAZEPOSE_FILES) == {"pose_detection", "pose_landmark_full"}


def test_checksums_of_the_fetched_files():
    for name in BLAZEPOSE_FILES:
        _path(name)
        blazepose_weights_path(name, check_sha256=True)


# --- sparsity ----------------------------------------------------------------------------------
def test_densify_block_sparse_csr():
    """4x4 with 2x2 blocks: block rows dense, block columns CSR, each block dense row-major."""
    dense = np.array([[1, 0, 2, 3], [0, 4, 0, 0], [0, 0, 0, 0], [5, 6, 0, 0]], np.float32)
    sparsity = dict(
        traversal_order=[0, 1, 2, 3],
        block_map=[0, 1],
        dim_metadata=[
            dict(format="DENSE", dense_size=2),
            dict(format="SPARSE_CSR", segments=np.array([0, 2, 3]), indices=np.array([0, 1, 0])),
            dict(format="DENSE", dense_size=2),
            dict(format="DENSE", dense_size=2),
        ],
    )
    values = np.array([1, 0, 0, 4, 2, 3, 0, 0, 0, 0, 5, 6], np.float32)
    np.testing.assert_array_equal(densify(values, (4, 4), sparsity), dense)


def test_densify_csr_column_major():
    """Plain CSR over columns (traversal order [1, 0]): values column by column."""
    dense = np.array([[0, 7, 0], [8, 0, 9]], np.float32)
    sparsity = dict(
        traversal_order=[1, 0],
        block_map=[],
        dim_metadata=[
            dict(format="DENSE", dense_size=3),
            dict(format="SPARSE_CSR", segments=np.array([0, 1, 2, 3]), indices=np.array([1, 0, 1])),
        ],
    )
    np.testing.assert_array_equal(densify(np.array([8, 7, 9], np.float32), (2, 3), sparsity), dense)
    bad = dict(sparsity, dim_metadata=[sparsity["dim_metadata"][0], dict(sparsity["dim_metadata"][1],
               indices=np.array([1, 0, 5]))])  # fmt: skip
    with pytest.raises(TFLiteError, match="out of range"):
        densify(np.array([8, 7, 9], np.float32), (2, 3), bad)


def test_detector_sparse_weights_densified():
    """The detector's 38 sparse filters densify to their shapes (values all used)."""
    graph = read_tflite(_path("pose_detection"))
    sparse = [t for t in graph.tensors if t.sparsity is not None]
    assert len(sparse) == 38
    for t in sparse:
        d = densify(t.data, t.shape, t.sparsity)
        assert d.shape == t.shape and np.count_nonzero(d) <= t.data.size <= math.prod(t.shape)


def test_speed_benchmark_times_both_models_beside_litert(litert, capsys):
    # The benchmark's real path, at one repeat: a row per model and batch, each with a LiteRT time
    # and the ratios; and the detector's sparse 1x1 weights that LiteRT skips and torch does not.
    from lt_core.benchmarks import blazepose as bench

    _path("pose_detection"), _path("pose_landmark_full")
    bench.main(["--repeats", "1", "--landmark-batches", "2", "--detector-batches", "1"])
    out = capsys.readouterr().out
    rows = [
        line for line in out.splitlines() if line.startswith("| landmark") or line.startswith("| detector")
    ]
    assert [row.split("|")[2].strip() for row in rows] == ["2", "1"], out
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert len(cells) == 11 and "n/a" not in cells, row
        assert all(float(r) > 0 for r in cells[-4:-1]), row  # the three ratios
        assert all(float(c) > 0 for c in cells[-1].split(" / ")), row  # compiling, two columns
    shares = {
        line.split(":")[0]: float(line.split(": ")[1].split(" %")[0])
        for line in out.splitlines()
        if "% of its" in line
    }
    assert shares["pose_landmark_full"] < 1.0 and shares["pose_detection"] > 50.0, shares
    sparse = [line for line in out.splitlines() if line.startswith("pose_detection, its 1x1")]
    assert len(sparse) == 1, out
    dense_ms, csr_ms = (float(part.split()[-2]) for part in sparse[0].split(": ")[1].split(", "))
    assert dense_ms > 0 and csr_ms > 0, sparse
