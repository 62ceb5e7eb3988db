"""TFLite flatbuffers -> PyTorch modules, for the float op set of MediaPipe's BlazePose models.

``load_tflite(path)`` reads a ``.tflite`` file (with the ``tflite`` package's generated flatbuffer
accessors; no TFLite runtime) and builds an equivalent :class:`TFLiteModule`:

- input: one float tensor, **NCHW** ``(B, C, H, W)``, any batch size, the graph's H, W, C; it is
  mapped once to the graph's value range with ``input_scale * x + input_offset`` (identity unless
  given), e.g. images in [0, 1] to a detector that wants [-1, 1];
- output: a dict keyed by the TFLite output tensor names, every graph output in the graph's order
  (or those named in ``outputs=``: the operators that feed only the others are left out, e.g.
  the landmark model's full-resolution segmentation decoder, 40% of its time);
  4D outputs are NCHW (the graph's NHWC ``(1, H, W, C)`` -> ``(B, C, H, W)``), others keep the
  graph's shape with the batch dimension free.

The graph runs in NCHW throughout (4D activations are NCHW tensors; the ops whose meaning depends
on element order, RESHAPE, DEPTH_TO_SPACE, CONCATENATION, PAD, broadcast constants, are remapped),
as a generated ``torch.fx`` graph (no interpreter loop, no per-op dict lookups). Weights are
converted once: fp16 constants DEQUANTIZE-d and sparse constants DENSIFY-ed at build time,
OHWI / 1HWC filters turned into OIHW, explicit symmetric PADs folded into the following VALID
convolutions. ``memory_format=torch.channels_last`` (the default) keeps the activations NHWC in
memory, which is faster on CPU for these depthwise-separable nets. ``fuse=True`` (the default)
runs each convolution with its activation or residual add as one oneDNN call on CPU in fp32
(``fuse_conv_epilogues``; the plain ops elsewhere): the landmark model 1.45x, the detector 1.3x
faster on 2 cores, within the same parity tolerances. ``onednn_graph=True`` (the default) runs
CPU fp32 inference through the whole graph compiled by oneDNN Graph (:class:`OneDNNGraphCache`:
TorchScript's fuser, per input shape, from its second call, checked against the eager graph):
another 1.5-1.8x on a single crop, faster than the TFLite interpreter on the landmark crops.

Supported operators: CONV_2D, DEPTHWISE_CONV_2D (fused NONE / RELU / RELU6 / RELU_N1_TO_1 / TANH,
SAME / VALID padding as TFLite pads: SAME puts the odd pixel at the bottom / right, any stride and
dilation), ADD (broadcasting, fused activation), PAD, MAX_POOL_2D, RESIZE_BILINEAR
(``align_corners`` or ``half_pixel_centers``), RESHAPE, LOGISTIC, CONCATENATION, DEPTH_TO_SPACE,
DEQUANTIZE (fp16 constants) and DENSIFY (TFLite's sparsity format: traversal order, block map,
DENSE / SPARSE_CSR dimensions). Anything else raises :class:`UnsupportedTFLiteError` naming the
operator, its index and its output tensor; a corrupt or truncated file raises :class:`TFLiteError`
with the path and what is wrong.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import operator
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, fx, nn
from torch.utils.weak import WeakIdKeyDictionary

__all__ = [
    "TFLiteError",
    "UnsupportedTFLiteError",
    "TFLiteModule",
    "TFLiteGraph",
    "read_tflite",
    "build_tflite_module",
    "load_tflite",
    "densify",
    "file_sha256",
    "fuse_conv_epilogues",
    "OneDNNGraphCache",
    "SUPPORTED_OPS",
]

SUPPORTED_OPS = (
    "ADD",
    "CONCATENATION",
    "CONV_2D",
    "DENSIFY",
    "DEPTHWISE_CONV_2D",
    "DEPTH_TO_SPACE",
    "DEQUANTIZE",
    "LOGISTIC",
    "MAX_POOL_2D",
    "PAD",
    "RESHAPE",
    "RESIZE_BILINEAR",
)


class TFLiteError(ValueError):
    """A ``.tflite`` file that cannot be read (corrupt, truncated, inconsistent)."""


class UnsupportedTFLiteError(TFLiteError):
    """A valid ``.tflite`` file using an operator or option this converter does not implement."""


def _tfl():
    try:
        import tflite  # noqa: PLC0415 (optional dependency, pinned in tools/requirements-core.txt)
    except ImportError as e:  # pragma: no cover
        raise ImportError("reading .tflite files needs the 'tflite' package: run `make setup`") from e
    return tflite


def _enum_names(cls) -> dict[int, str]:
    return {v: k for k, v in vars(cls).items() if not k.startswith("_") and isinstance(v, int)}


_NP_DTYPES = {"FLOAT32": np.float32, "FLOAT16": np.float16, "INT32": np.int32, "INT64": np.int64,
              "UINT8": np.uint8, "INT8": np.int8, "INT16": np.int16, "BOOL": np.bool_}  # fmt: skip


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------
@dataclass
class TensorInfo:
    index: int
    name: str
    shape: tuple[int, ...]
    dtype: str  # TFLite TensorType name
    data: np.ndarray | None  # constant contents (raw, in the stored dtype and layout), else None
    sparsity: dict | None = None  # for sparse constants: traversal_order, block_map, dim_metadata
    quantized: bool = False


@dataclass
class OpInfo:
    index: int
    name: str  # BuiltinOperator name (or "CUSTOM:<code>")
    inputs: list[int]
    outputs: list[int]
    options: dict = field(default_factory=dict)


@dataclass
class TFLiteGraph:
    """The parsed contents of a ``.tflite`` file's first subgraph."""

    path: str
    sha256: str
    tensors: list[TensorInfo]
    ops: list[OpInfo]
    inputs: list[int]
    outputs: list[int]
    description: str = ""


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


_ACTIVATIONS = {0: "NONE", 1: "RELU", 2: "RELU_N1_TO_1", 3: "RELU6", 4: "TANH", 5: "SIGN_BIT"}
_PADDING = {0: "SAME", 1: "VALID"}


def _options(tfl, op_name: str, op) -> dict:
    """The builtin options of the supported operators, as plain dicts."""
    table = op.BuiltinOptions()

    def init(cls):
        o = cls()
        if table is not None:
            o.Init(table.Bytes, table.Pos)
        return o if table is not None else None

    if op_name in ("CONV_2D", "DEPTHWISE_CONV_2D"):
        o = init(tfl.Conv2DOptions if op_name == "CONV_2D" else tfl.DepthwiseConv2DOptions)
        if o is None:
            raise TFLiteError(f"{op_name} without options")
        d = dict(
            padding=_PADDING.get(o.Padding(), o.Padding()),
            stride=(o.StrideH(), o.StrideW()),
            dilation=(o.DilationHFactor(), o.DilationWFactor()),
            activation=_ACTIVATIONS.get(o.FusedActivationFunction(), o.FusedActivationFunction()),
        )
        if op_name == "DEPTHWISE_CONV_2D":
            d["depth_multiplier"] = o.DepthMultiplier()
        return d
    if op_name == "MAX_POOL_2D":
        o = init(tfl.Pool2DOptions)
        return dict(
            padding=_PADDING.get(o.Padding(), o.Padding()),
            stride=(o.StrideH(), o.StrideW()),
            filter=(o.FilterHeight(), o.FilterWidth()),
            activation=_ACTIVATIONS.get(o.FusedActivationFunction(), o.FusedActivationFunction()),
        )
    if op_name == "ADD":
        o = init(tfl.AddOptions)
        act = 0 if o is None else o.FusedActivationFunction()
        return dict(activation=_ACTIVATIONS.get(act, act))
    if op_name == "CONCATENATION":
        o = init(tfl.ConcatenationOptions)
        return dict(axis=o.Axis(), activation=_ACTIVATIONS.get(o.FusedActivationFunction(), "?"))
    if op_name == "RESIZE_BILINEAR":
        o = init(tfl.ResizeBilinearOptions)
        return dict(align_corners=bool(o.AlignCorners()), half_pixel_centers=bool(o.HalfPixelCenters()))
    if op_name == "DEPTH_TO_SPACE":
        return dict(block_size=init(tfl.DepthToSpaceOptions).BlockSize())
    return {}


def _index_vector(tfl, kind: int, table) -> np.ndarray:
    cls = {1: tfl.Int32Vector, 2: tfl.Uint16Vector, 3: tfl.Uint8Vector}.get(kind)
    if cls is None or table is None:
        raise TFLiteError(f"sparse dimension metadata with index vector type {kind}")
    v = cls()
    v.Init(table.Bytes, table.Pos)
    if v.ValuesLength() == 0:
        return np.zeros(0, np.int64)
    return np.asarray(v.ValuesAsNumpy()).astype(np.int64)


def _sparsity(tfl, sp) -> dict:
    dims = []
    for i in range(sp.DimMetadataLength()):
        dm = sp.DimMetadata(i)
        if dm.Format() == 0:  # DENSE
            dims.append(dict(format="DENSE", dense_size=dm.DenseSize()))
        elif dm.Format() == 1:  # SPARSE_CSR
            dims.append(
                dict(
                    format="SPARSE_CSR",
                    segments=_index_vector(tfl, dm.ArraySegmentsType(), dm.ArraySegments()),
                    indices=_index_vector(tfl, dm.ArrayIndicesType(), dm.ArrayIndices()),
                )
            )
        else:
            raise TFLiteError(f"sparse dimension format {dm.Format()}")
    return dict(
        traversal_order=[int(v) for v in (sp.TraversalOrderAsNumpy() if sp.TraversalOrderLength() else [])],
        block_map=[int(v) for v in (sp.BlockMapAsNumpy() if sp.BlockMapLength() else [])],
        dim_metadata=dims,
    )


def read_tflite(source: str | os.PathLike | bytes, *, name: str | None = None) -> TFLiteGraph:
    """Parse a ``.tflite`` file (path or bytes) into a :class:`TFLiteGraph` (no torch involved)."""
    if isinstance(source, bytes | bytearray):
        data, path = bytes(source), name or "<bytes>"
    else:
        path = str(source)
        try:
            data = Path(path).read_bytes()
        except OSError as e:
            raise TFLiteError(f"{path}: cannot read: {e}") from e
    if len(data) < 16:
        raise TFLiteError(f"{path}: {len(data)} bytes, too short to be a TFLite file (truncated?)")
    if data[4:8] != b"TFL3":
        raise TFLiteError(f"{path}: not a TFLite flatbuffer (identifier {data[4:8]!r}, expected b'TFL3')")
    try:
        return _parse(data, path)
    except TFLiteError as e:
        raise TFLiteError(f"{path}: {e}") from e
    except Exception as e:  # flatbuffer accessors on a damaged buffer fail in arbitrary ways
        raise TFLiteError(
            f"{path}: corrupt or truncated TFLite file ({len(data)} bytes): {type(e).__name__}: {e}"
        ) from e


def _parse(data: bytes, path: str) -> TFLiteGraph:
    tfl = _tfl()
    op_names = _enum_names(tfl.BuiltinOperator)
    type_names = _enum_names(tfl.TensorType)
    model = tfl.Model.GetRootAsModel(data, 0)
    if model.SubgraphsLength() < 1:
        raise TFLiteError("no subgraph")
    g = model.Subgraphs(0)
    n_buffers = model.BuffersLength()

    def buffer_bytes(b: int) -> bytes | None:
        if b <= 0:
            return None
        if b >= n_buffers:
            raise TFLiteError(f"buffer index {b} out of range ({n_buffers} buffers)")
        buf = model.Buffers(b)
        if buf.Offset() > 1:  # large models keep buffers after the flatbuffer
            off, size = buf.Offset(), buf.Size()
            if off + size > len(data):
                raise TFLiteError(f"buffer {b} [{off}, {off + size}) beyond the end of the file (truncated?)")
            return data[off : off + size]
        if buf.DataLength() == 0:
            return None
        raw = buf.DataAsNumpy()
        return raw.tobytes()

    tensors = []
    for i in range(g.TensorsLength()):
        t = g.Tensors(i)
        tname = (t.Name() or b"").decode("utf-8", "replace")
        shape = tuple(int(s) for s in t.ShapeAsNumpy()) if t.ShapeLength() else ()
        dtype = type_names.get(t.Type(), f"type{t.Type()}")
        raw = buffer_bytes(t.Buffer())
        sp = t.Sparsity()
        sparsity = _sparsity(tfl, sp) if sp is not None else None
        q = t.Quantization()
        quantized = q is not None and (q.ScaleLength() > 0 or q.ZeroPointLength() > 0)
        arr = None
        if raw is not None:
            np_dtype = _NP_DTYPES.get(dtype)
            if np_dtype is None:
                arr = np.frombuffer(raw, np.uint8)
            else:
                itemsize = np.dtype(np_dtype).itemsize
                if len(raw) % itemsize:
                    raise TFLiteError(f"tensor {i} '{tname}': {len(raw)} bytes, not a multiple of {dtype}")
                arr = np.frombuffer(raw, np_dtype)
                if sparsity is None:
                    if arr.size != math.prod(shape):
                        raise TFLiteError(
                            f"tensor {i} '{tname}': {arr.size} values stored for shape {list(shape)}"
                        )
                    arr = arr.reshape(shape)
        tensors.append(TensorInfo(i, tname, shape, dtype, arr, sparsity, quantized))

    def check_index(k: int, what: str) -> int:
        if not -1 <= k < len(tensors):
            raise TFLiteError(f"{what}: tensor index {k} out of range ({len(tensors)} tensors)")
        return k

    codes = []
    for i in range(model.OperatorCodesLength()):
        oc = model.OperatorCodes(i)
        code = max(oc.BuiltinCode(), oc.DeprecatedBuiltinCode())
        n = op_names.get(code, f"BUILTIN_{code}")
        if n == "CUSTOM":
            n = "CUSTOM:" + (oc.CustomCode() or b"").decode("utf-8", "replace")
        codes.append(n)
    ops = []
    for i in range(g.OperatorsLength()):
        op = g.Operators(i)
        if not 0 <= op.OpcodeIndex() < len(codes):
            raise TFLiteError(f"operator {i}: opcode index {op.OpcodeIndex()} out of range")
        n = codes[op.OpcodeIndex()]
        ins = (
            [check_index(int(k), f"operator {i} ({n})") for k in op.InputsAsNumpy()]
            if op.InputsLength()
            else []
        )
        outs = (
            [check_index(int(k), f"operator {i} ({n})") for k in op.OutputsAsNumpy()]
            if op.OutputsLength()
            else []
        )
        opts = _options(tfl, n, op) if n in SUPPORTED_OPS else {}
        ops.append(OpInfo(i, n, ins, outs, opts))
    inputs = [check_index(int(k), "graph input") for k in g.InputsAsNumpy()] if g.InputsLength() else []
    outputs = [check_index(int(k), "graph output") for k in g.OutputsAsNumpy()] if g.OutputsLength() else []
    desc = (model.Description() or b"").decode("utf-8", "replace")
    return TFLiteGraph(path, hashlib.sha256(data).hexdigest(), tensors, ops, inputs, outputs, desc)


# --------------------------------------------------------------------------------------------
# Sparse constants
# --------------------------------------------------------------------------------------------
def densify(values: np.ndarray, shape: tuple[int, ...], sparsity: dict) -> np.ndarray:
    """The dense tensor of a TFLite sparse constant (``SparsityParameters``), vectorised.

    The stored tensor is a tree: one level per entry of ``traversal_order`` (the original
    dimensions, then the block dimensions ``rank + k`` standing for block ``k`` of original
    dimension ``block_map[k]``). A DENSE level of size n gives each parent position p the children
    ``p * n + j`` with coordinate j; a SPARSE_CSR level gives p the children ``segments[p] ..
    segments[p + 1] - 1`` with coordinates ``indices[child]``. The leaves' positions index
    ``values``. An original dimension that is blocked has coordinate ``block * size + inner``.
    """
    rank = len(shape)
    order = list(sparsity["traversal_order"])
    block_map = list(sparsity["block_map"])
    dims = sparsity["dim_metadata"]
    if sorted(order) != list(range(rank + len(block_map))) or len(dims) != len(order):
        raise TFLiteError(
            f"sparsity: traversal order {order} does not fit rank {rank} with block map {block_map} "
            f"and {len(dims)} dimension metadata"
        )
    pos = np.zeros(1, np.int64)
    coords: list[np.ndarray] = []
    for level, dm in enumerate(dims):
        if dm["format"] == "DENSE":
            n = int(dm["dense_size"])
            m = len(pos)
            pos = (pos[:, None] * n + np.arange(n)).reshape(-1)
            coords = [np.repeat(c, n) for c in coords] + [np.tile(np.arange(n), m)]
        else:
            seg, idx = dm["segments"], dm["indices"]
            if len(pos) and pos.max() + 1 >= len(seg):
                raise TFLiteError(f"sparsity level {level}: {len(seg)} segments for {pos.max() + 1} parents")
            starts = seg[pos]
            counts = seg[pos + 1] - starts
            if (counts < 0).any():
                raise TFLiteError(f"sparsity level {level}: decreasing segments")
            total = int(counts.sum())
            parent = np.repeat(np.arange(len(pos)), counts)
            within = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
            pos = np.repeat(starts, counts) + within
            if total and pos.max() >= len(idx):
                raise TFLiteError(f"sparsity level {level}: segments point past {len(idx)} indices")
            coords = [c[parent] for c in coords] + [idx[pos]]
    full = []
    for d in range(rank):
        c = coords[order.index(d)]
        if d in block_map:
            lb = order.index(rank + block_map.index(d))
            c = c * int(dims[lb]["dense_size"]) + coords[lb]
        if len(c) and (c.min() < 0 or c.max() >= shape[d]):
            raise TFLiteError(f"sparsity: coordinate out of range in dimension {d} of shape {list(shape)}")
        full.append(c)
    if len(pos) and pos.max() >= values.size:
        raise TFLiteError(f"sparsity: {values.size} values stored, position {pos.max()} needed")
    dense = np.zeros(shape, values.dtype)
    dense[tuple(full)] = values.reshape(-1)[pos]
    return dense


# --------------------------------------------------------------------------------------------
# Building the module
# --------------------------------------------------------------------------------------------
_NHWC_TO_NCHW_AXIS = {0: 0, 1: 2, 2: 3, 3: 1}


def _to_nchw_perm(x: Tensor) -> Tensor:
    return x.permute(0, 3, 1, 2)


def _reshape_from_nchw(x: Tensor, shape: list[int]) -> Tensor:
    return x.permute(0, 2, 3, 1).reshape(shape)


def _depth_to_space(x: Tensor, block: int) -> Tensor:
    # NHWC semantics: out[b, h*bs + i, w*bs + j, c] = in[b, h, w, (i*bs + j) * C + c], here in NCHW.
    b, c, h, w = x.shape
    co = c // (block * block)
    return x.reshape(b, block, block, co, h, w).permute(0, 3, 4, 1, 5, 2).reshape(b, co, h * block, w * block)


def _relu_n1_to_1(x: Tensor) -> Tensor:
    return x.clamp_(-1.0, 1.0)


def _relu6(x: Tensor) -> Tensor:
    # hardtanh, not F.relu6: the same values, and the op oneDNN Graph fuses into a convolution;
    # out of place: a traced in-place hardtanh_ crashes the fuser (torch 2.13).
    return F.hardtanh(x, 0.0, 6.0)


# TFLite's fused activations (in-place where the graph owns the tensor).
_ACTIVATION_FNS = {"RELU": F.relu_, "RELU6": _relu6, "RELU_N1_TO_1": _relu_n1_to_1, "TANH": torch.tanh_}


def _same_pads(size: int, k: int, s: int, d: int) -> tuple[int, int]:
    out = -(-size // s)
    total = max((out - 1) * s + (k - 1) * d + 1 - size, 0)
    return total // 2, total - total // 2


class _PointwiseConv(nn.Module):
    """A 1x1 convolution (stride 1, no padding) on NCHW input as one batched GEMM with the bias.

    ``W @ x`` on the (B, C, H*W) view (NCHW memory) or ``x @ W^T`` on the (B, H, W, C) view
    (channels_last memory): faster on CPU than ``conv2d``, which for 1x1 filters either unfolds the
    input (one thread) or reorders it for oneDNN (several threads).
    """

    def __init__(self, weight: Tensor, bias: np.ndarray | None, nhwc: bool):
        super().__init__()
        self.nhwc = nhwc
        self.weight = nn.Parameter(weight)  # (Cout, Cin)
        b = torch.zeros(weight.shape[0]) if bias is None else torch.from_numpy(bias.copy())
        self.bias = nn.Parameter(b if nhwc else b[:, None])  # (Cout,) or (Cout, 1)

    def forward(self, x: Tensor) -> Tensor:
        if self.nhwc:  # channels_last memory: (B, H, W, C) @ W^T, result channels_last again
            return F.linear(x.permute(0, 2, 3, 1), self.weight, self.bias).permute(0, 3, 1, 2)
        b, c, h, w = x.shape
        y = torch.baddbmm(self.bias, self.weight.expand(b, -1, -1), x.reshape(b, c, h * w))
        return y.view(b, -1, h, w)


class TFLiteModule(nn.Module):
    """A TFLite graph as a torch module: NCHW float input, dict of outputs keyed by tensor name.

    Attributes: ``input_shape`` (C, H, W) the graph expects, ``output_names``, ``output_shapes``
    (as returned, batch 1), ``sha256`` and ``source`` of the file it was built from.
    """

    def __init__(self, net: fx.GraphModule, *, input_shape, output_names, output_shapes, sha256, source,
                 input_scale: float = 1.0, input_offset: float = 0.0,
                 memory_format: torch.memory_format = torch.channels_last):  # fmt: skip
        super().__init__()
        self.net = net
        self.input_shape = tuple(input_shape)
        self.output_names = tuple(output_names)
        self.output_shapes = dict(output_shapes)
        self.sha256 = sha256
        self.source = source
        self.input_scale = float(input_scale)
        self.input_offset = float(input_offset)
        self.memory_format = memory_format
        # Set by build_tflite_module(onednn_graph=True): see OneDNNGraphCache.
        self.onednn_graph: OneDNNGraphCache | None = None
        self.register_load_state_dict_post_hook(TFLiteModule._weights_loaded)

    def _weights_loaded(self, incompatible_keys) -> None:
        if self.onednn_graph is not None:
            self.onednn_graph.weights_replaced()

    def forward(self, x: Tensor) -> dict[str, Tensor]:
        if x.dim() != 4 or tuple(x.shape[1:]) != self.input_shape:
            raise ValueError(
                f"{Path(self.source).name}: expected input (B, {', '.join(map(str, self.input_shape))}), "
                f"got {tuple(x.shape)}"
            )
        if self.input_scale != 1.0 or self.input_offset != 0.0:
            x = x * self.input_scale + self.input_offset
        if self.memory_format is not torch.contiguous_format:
            x = x.contiguous(memory_format=self.memory_format)
        if self.onednn_graph is not None and self.onednn_graph.applies(self.net, x):
            return self.onednn_graph(self.net, x)
        return self.net(x)

    def extra_repr(self) -> str:
        return (
            f"source={Path(self.source).name!r}, input={self.input_shape}, outputs={list(self.output_names)}"
        )


class _Builder:
    def __init__(self, graph: TFLiteGraph, memory_format: torch.memory_format):
        self.g = graph
        self.root = nn.Module()
        self.fx = fx.Graph()
        self.values: dict[int, fx.Node] = {}  # tensor index -> fx node (4D: NCHW)
        self.consts: dict[int, np.ndarray] = {}  # tensor index -> folded constant (TFLite layout)
        self.memory_format = memory_format
        self.n_modules = 0
        self.consumers: dict[int, list[OpInfo]] = {}
        for op in graph.ops:
            for k in op.inputs:
                self.consumers.setdefault(k, []).append(op)
        self.pad_folds: dict[int, tuple[int, tuple[int, int]]] = {}  # conv op index -> (pad input, (ph, pw))

    # -- helpers ---------------------------------------------------------------------------
    def t(self, k: int) -> TensorInfo:
        return self.g.tensors[k]

    def err(self, op: OpInfo, what: str, unsupported: bool = True) -> TFLiteError:
        out = self.t(op.outputs[0]).name if op.outputs else "?"
        cls = UnsupportedTFLiteError if unsupported else TFLiteError
        return cls(f"{self.g.path}: operator #{op.index} {op.name} (output tensor '{out}'): {what}")

    def const(self, op: OpInfo, k: int, what: str) -> np.ndarray:
        if k in self.consts:
            return self.consts[k]
        t = self.t(k)
        if t.data is None or t.sparsity is not None:
            raise self.err(op, f"{what} (tensor '{t.name}') must be a constant")
        return t.data

    def value(self, op: OpInfo, k: int) -> fx.Node:
        if k not in self.values:
            t = self.t(k)
            kind = (
                "a constant" if (t.data is not None or k in self.consts) else "not computed by any operator"
            )
            raise self.err(op, f"input tensor '{t.name}' is {kind}; only variable data inputs are supported")
        t = self.t(k)
        if t.dtype != "FLOAT32" or t.quantized:
            raise self.err(op, f"input tensor '{t.name}' is {t.dtype}{' (quantized)' if t.quantized else ''}")
        return self.values[k]

    def add_module(self, kind: str, module: nn.Module) -> str:
        name = f"{kind}{self.n_modules:03d}"
        self.n_modules += 1
        self.root.add_module(name, module)
        return name

    def activation(self, op: OpInfo, node: fx.Node, act: str) -> fx.Node:
        if act == "NONE":
            return node
        fn = _ACTIVATION_FNS.get(act)
        if fn is None:
            raise self.err(op, f"fused activation {act}")
        return self.fx.call_function(fn, (node,))

    # -- build ---------------------------------------------------------------------------
    def build(self) -> tuple[fx.GraphModule, tuple[int, ...]]:
        g = self.g
        if len(g.inputs) != 1:
            raise UnsupportedTFLiteError(f"{g.path}: {len(g.inputs)} graph inputs, only one is supported")
        tin = self.t(g.inputs[0])
        if len(tin.shape) != 4 or tin.dtype != "FLOAT32" or tin.shape[0] != 1:
            raise UnsupportedTFLiteError(
                f"{g.path}: input '{tin.name}' is {tin.dtype} {list(tin.shape)}, not FLOAT32 (1, H, W, C)"
            )
        self.values[g.inputs[0]] = self.fx.placeholder("x")
        self._plan_pad_folds()
        for op in g.ops:
            self._op(op)
        outs = {}
        for k in g.outputs:
            t = self.t(k)
            if k not in self.values:
                raise UnsupportedTFLiteError(f"{g.path}: output '{t.name}' is not computed from the input")
            node = self.values[k]
            outs[t.name] = node
        self.fx.output(outs)
        self.fx.lint()
        gm = fx.GraphModule(self.root, self.fx, class_name="TFLiteNet")
        n, h, w, c = tin.shape
        return gm, (c, h, w)

    def _plan_pad_folds(self) -> None:
        """PAD (spatial, symmetric, zero) whose only consumers are VALID convs -> conv padding."""
        for op in self.g.ops:
            if op.name != "PAD" or len(op.inputs) != 2 or op.outputs[0] in self.g.outputs:
                continue
            t = self.t(op.inputs[1])
            if t.data is None or t.data.shape != (4, 2):
                continue
            p = t.data.astype(np.int64)
            if p[0].any() or p[3].any() or p[1, 0] != p[1, 1] or p[2, 0] != p[2, 1]:
                continue
            users = self.consumers.get(op.outputs[0], [])
            if not users or any(
                u.name not in ("CONV_2D", "DEPTHWISE_CONV_2D")
                or u.options.get("padding") != "VALID"
                or u.inputs[0] != op.outputs[0]
                for u in users
            ):
                continue
            for u in users:
                self.pad_folds[u.index] = (op.inputs[0], (int(p[1, 0]), int(p[2, 0])))
            self.pad_folds[-1 - op.index] = (op.inputs[0], (0, 0))  # marks the PAD as folded

    def _op(self, op: OpInfo) -> None:
        handler: Callable | None = getattr(self, "_op_" + op.name.lower(), None)
        if handler is None or op.name not in SUPPORTED_OPS:
            raise self.err(op, f"operator not supported (supported: {', '.join(SUPPORTED_OPS)})")
        if len(op.outputs) != 1:
            raise self.err(op, f"{len(op.outputs)} outputs")
        handler(op)

    def _set(self, op: OpInfo, node: fx.Node) -> None:
        self.values[op.outputs[0]] = node

    # -- constant ops ----------------------------------------------------------------------
    def _op_dequantize(self, op: OpInfo) -> None:
        t = self.t(op.inputs[0])
        if op.inputs[0] in self.consts:
            src = self.consts[op.inputs[0]]
        elif t.data is not None and t.sparsity is None:
            src = t.data
        else:
            raise self.err(op, f"DEQUANTIZE of a non-constant or sparse tensor '{t.name}'")
        if src.dtype != np.float16 or t.quantized:
            raise self.err(op, f"DEQUANTIZE of {t.dtype}{' (quantized)' if t.quantized else ''} (only fp16)")
        self.consts[op.outputs[0]] = src.astype(np.float32)

    def _op_densify(self, op: OpInfo) -> None:
        t = self.t(op.inputs[0])
        if t.data is None or t.sparsity is None:
            raise self.err(op, f"DENSIFY of '{t.name}', which is not a sparse constant")
        try:
            self.consts[op.outputs[0]] = densify(t.data, self.t(op.outputs[0]).shape, t.sparsity)
        except TFLiteError as e:
            raise self.err(op, f"tensor '{t.name}': {e}", unsupported=False) from e

    # -- layers ----------------------------------------------------------------------------
    def _conv(self, op: OpInfo, depthwise: bool) -> None:
        o = op.options
        if o["padding"] not in ("SAME", "VALID"):
            raise self.err(op, f"padding {o['padding']}")
        if op.index in self.pad_folds:
            src_k, (ph, pw) = self.pad_folds[op.index]
            x = self.value(op, src_k)
            in_shape = self.t(src_k).shape
        else:
            x = self.value(op, op.inputs[0])
            in_shape = self.t(op.inputs[0]).shape
            ph = pw = 0
        w = self.const(op, op.inputs[1], "filter").astype(np.float32)
        bias = None
        if len(op.inputs) > 2 and op.inputs[2] >= 0:
            bias = self.const(op, op.inputs[2], "bias").astype(np.float32).reshape(-1)
        if w.ndim != 4:
            raise self.err(op, f"filter of shape {list(w.shape)}")
        cin = self.t(op.inputs[0]).shape[3]
        if depthwise:  # (1, KH, KW, Cin * M) -> (Cin * M, 1, KH, KW), groups = Cin
            cout = w.shape[3]
            if cout % cin:
                raise self.err(op, f"depthwise filter with {cout} channels for {cin} input channels")
            weight = w.transpose(3, 0, 1, 2)
            groups = cin
        else:  # (Cout, KH, KW, Cin / groups) -> OIHW
            cout = w.shape[0]
            weight = w.transpose(0, 3, 1, 2)
            if cin % w.shape[3]:
                raise self.err(op, f"filter of {w.shape[3]} input channels for {cin} channels")
            groups = cin // w.shape[3]
        kh, kw = weight.shape[2:]
        sh, sw = o["stride"]
        dh, dw = o["dilation"]
        pad_pre = None
        if o["padding"] == "SAME":
            ph0, ph1 = _same_pads(in_shape[1], kh, sh, dh)
            pw0, pw1 = _same_pads(in_shape[2], kw, sw, dw)
            if ph0 == ph1 and pw0 == pw1:
                ph, pw = ph0, pw0
            else:
                pad_pre = (pw0, pw1, ph0, ph1)
        pointwise = (kh, kw, sh, sw, ph, pw, groups) == (1, 1, 1, 1, 0, 0, 1) and pad_pre is None
        if pointwise:
            nhwc = self.memory_format is torch.channels_last
            conv = _PointwiseConv(torch.from_numpy(weight.reshape(cout, cin).copy()), bias, nhwc=nhwc)
        else:
            conv = nn.Conv2d(
                cin, cout, (kh, kw), (sh, sw), (ph, pw), (dh, dw), groups, bias=False, device="meta"
            )
            conv.weight = nn.Parameter(torch.from_numpy(weight).contiguous(memory_format=self.memory_format))
            if bias is not None:
                conv.bias = nn.Parameter(torch.from_numpy(bias.copy()))
        name = self.add_module("dwconv" if depthwise else "conv", conv)
        if pad_pre is not None:
            x = self.fx.call_function(F.pad, (x, pad_pre))
        y = self.fx.call_module(name, (x,))
        self._set(op, self.activation(op, y, o["activation"]))

    def _op_conv_2d(self, op: OpInfo) -> None:
        self._conv(op, depthwise=False)

    def _op_depthwise_conv_2d(self, op: OpInfo) -> None:
        self._conv(op, depthwise=True)

    def _op_pad(self, op: OpInfo) -> None:
        if -1 - op.index in self.pad_folds:  # folded into the consumers
            return
        if len(op.inputs) != 2:
            raise self.err(op, "PAD with a constant value input (PADV2 form)")
        t = self.t(op.inputs[0])
        p = self.const(op, op.inputs[1], "paddings").astype(np.int64)
        rank = len(t.shape)
        if p.shape != (rank, 2):
            raise self.err(
                op, f"paddings of shape {list(p.shape)} for a rank-{rank} input", unsupported=False
            )
        if p[0].any():
            raise self.err(op, "padding of the batch dimension")
        if rank == 4:
            p = p[[0, 3, 1, 2]]  # NHWC -> NCHW
        flat = tuple(int(v) for row in p[::-1][:-1] for v in row)  # F.pad: last dimension first
        self._set(op, self.fx.call_function(F.pad, (self.value(op, op.inputs[0]), flat)))

    def _op_max_pool_2d(self, op: OpInfo) -> None:
        o = op.options
        x = self.value(op, op.inputs[0])
        shape = self.t(op.inputs[0]).shape
        kh, kw = o["filter"]
        sh, sw = o["stride"]
        if o["padding"] == "SAME":
            ph0, ph1 = _same_pads(shape[1], kh, sh, 1)
            pw0, pw1 = _same_pads(shape[2], kw, sw, 1)
            if ph0 or ph1 or pw0 or pw1:  # TFLite ignores the padded cells: pad with -inf
                x = self.fx.call_function(F.pad, (x, (pw0, pw1, ph0, ph1)), {"value": float("-inf")})
        elif o["padding"] != "VALID":
            raise self.err(op, f"padding {o['padding']}")
        y = self.fx.call_function(F.max_pool2d, (x, (kh, kw), (sh, sw)))
        self._set(op, self.activation(op, y, o["activation"]))

    def _layout_operand(self, op: OpInfo, k: int, out_rank: int) -> fx.Node:
        """A data operand for a broadcasting op: variable, or a constant as a buffer (NCHW if 4D)."""
        t = self.t(k)
        if k in self.values:
            if len(t.shape) != out_rank:
                raise self.err(
                    op, f"broadcast of variable '{t.name}' of rank {len(t.shape)} to rank {out_rank}"
                )
            return self.value(op, k)
        c = self.const(op, k, "operand").astype(np.float32)
        if c.ndim < out_rank:
            c = c.reshape((1,) * (out_rank - c.ndim) + c.shape)
        if out_rank == 4:
            c = c.transpose(0, 3, 1, 2)
            if c.shape[0] != 1:
                raise self.err(op, "constant operand with a batch dimension")
        name = self.add_module("const", nn.Module())
        getattr(self.root, name).register_buffer("value", torch.from_numpy(np.ascontiguousarray(c)))
        return self.fx.get_attr(f"{name}.value")

    def _op_add(self, op: OpInfo) -> None:
        rank = len(self.t(op.outputs[0]).shape)
        a, b = (self._layout_operand(op, k, rank) for k in op.inputs)
        self._set(
            op, self.activation(op, self.fx.call_function(operator.add, (a, b)), op.options["activation"])
        )

    def _op_concatenation(self, op: OpInfo) -> None:
        rank = len(self.t(op.outputs[0]).shape)
        axis = op.options["axis"] % rank
        if axis == 0:
            raise self.err(op, "concatenation along the batch dimension")
        if rank == 4:
            axis = _NHWC_TO_NCHW_AXIS[axis]
        xs = [self._layout_operand(op, k, rank) for k in op.inputs]
        y = self.fx.call_function(torch.cat, (xs,), {"dim": axis})
        self._set(op, self.activation(op, y, op.options["activation"]))

    def _op_reshape(self, op: OpInfo) -> None:
        tin, tout = self.t(op.inputs[0]), self.t(op.outputs[0])
        x = self.value(op, op.inputs[0])
        if not tin.shape or not tout.shape or tin.shape[0] != tout.shape[0]:
            raise self.err(op, f"reshape {list(tin.shape)} -> {list(tout.shape)} moves the batch dimension")
        if math.prod(tin.shape) != math.prod(tout.shape):
            raise self.err(op, f"reshape {list(tin.shape)} -> {list(tout.shape)}", unsupported=False)
        shape = [-1, *tout.shape[1:]]
        if len(tin.shape) == 4:
            y = self.fx.call_function(_reshape_from_nchw, (x, shape))
        else:
            y = self.fx.call_method("reshape", (x, shape))
        if len(tout.shape) == 4:
            y = self.fx.call_function(_to_nchw_perm, (y,))
        self._set(op, y)

    def _op_logistic(self, op: OpInfo) -> None:
        self._set(op, self.fx.call_function(torch.sigmoid, (self.value(op, op.inputs[0]),)))

    def _op_resize_bilinear(self, op: OpInfo) -> None:
        o = op.options
        size = tuple(int(v) for v in self.const(op, op.inputs[1], "size").reshape(-1))
        if len(size) != 2:
            raise self.err(op, f"size {list(size)}", unsupported=False)
        if o["align_corners"] and o["half_pixel_centers"]:
            raise self.err(op, "align_corners and half_pixel_centers both set")
        if not o["align_corners"] and not o["half_pixel_centers"]:
            raise self.err(op, "legacy sampling (align_corners=False, half_pixel_centers=False)")
        x = self.value(op, op.inputs[0])
        y = self.fx.call_function(
            F.interpolate, (x,), {"size": size, "mode": "bilinear", "align_corners": o["align_corners"]}
        )
        self._set(op, y)

    def _op_depth_to_space(self, op: OpInfo) -> None:
        bs = op.options["block_size"]
        if len(self.t(op.inputs[0]).shape) != 4 or bs < 1:
            raise self.err(op, f"block size {bs} on shape {list(self.t(op.inputs[0]).shape)}")
        self._set(op, self.fx.call_function(_depth_to_space, (self.value(op, op.inputs[0]), bs)))


def _output_tensors(graph: TFLiteGraph, names) -> list[int]:
    """The graph's output tensor indices named in ``names`` (None: all), in the graph's order."""
    available = [graph.tensors[k].name for k in graph.outputs]
    if names is None:
        return list(graph.outputs)
    if isinstance(names, str):
        raise TypeError(f"outputs must be a sequence of output names, got the string {names!r}")
    unknown = [n for n in names if n not in available]
    if unknown or not names:
        raise ValueError(
            f"{Path(graph.path).name}: outputs {list(names)} must be some of the graph's outputs {available}"
        )
    return [k for k in graph.outputs if graph.tensors[k].name in set(names)]


def _finish_outputs(gm: fx.GraphModule, graph: TFLiteGraph, outputs: list[int]) -> None:
    """Keep only ``outputs`` (tensor indices), dropping the operators that fed only the others;
    4D outputs: the internal NCHW tensors, made contiguous (not left as channels_last views)."""
    out_node = next(n for n in gm.graph.nodes if n.op == "output")
    every = dict(out_node.args[0])
    outs = {}
    with gm.graph.inserting_before(out_node):
        for k in outputs:
            t = graph.tensors[k]
            outs[t.name] = every[t.name]
            if len(t.shape) == 4:
                outs[t.name] = gm.graph.call_method("contiguous", (outs[t.name],))
    out_node.args = (outs,)
    gm.graph.eliminate_dead_code()
    gm.delete_all_unused_submodules()
    gm.recompile()


# Conv epilogues fused into oneDNN calls (CPU, fp32)
# --------------------------------------------------------------------------------------------
# The graphs are chains of convolution -> ReLU6 and convolution -> residual ADD: run as separate
# ops, every activation and every add is one more pass over the feature map (a third of the
# landmark model's time on a 2-core CPU, with the bias copy of each GEMM). oneDNN's post-ops run
# them inside the convolution (``torch.ops.mkldnn._convolution_pointwise``, what inductor emits for
# CPU); elsewhere (CUDA, autocast, autograd) the same node runs the plain ops.
# Each fused activation (by its TFLite name: fx writes names, not functions, into the code it
# generates) as a oneDNN post-op and its scalars.
_POST_OPS = {
    "RELU": ("relu", []),
    "RELU6": ("hardtanh", [0.0, 6.0]),
    "RELU_N1_TO_1": ("hardtanh", [-1.0, 1.0]),
    "TANH": ("tanh", []),
}
_ACTIVATION_NAMES = {fn: name for name, fn in _ACTIVATION_FNS.items()}


def _onednn_usable(x: Tensor, weight: Tensor) -> bool:
    return (
        not torch.jit.is_tracing()  # traced for oneDNN Graph: the plain ops, which it fuses itself
        and x.device.type == "cpu"
        and x.dtype == weight.dtype == torch.float32
        and torch.backends.mkldnn.is_available()
        and not torch.is_autocast_enabled("cpu")
        and not (torch.is_grad_enabled() and (x.requires_grad or weight.requires_grad))
    )


# Each weight in the blocked layout oneDNN's convolution wants for the last input shape it met:
# unpacked, every call reorders every filter (a tenth of the landmark model's time on 2 cores).
# Keyed by the parameter itself; repacked when its values (version counter, storage) or the input
# shape change, so a loaded state_dict or another batch size is never served stale weights.
# (Tried on 2026-12-21: each fused convolution as a module holding its packed weights. 3-7 % faster
# per forward alone, identical outputs, but the node's output rate was lower: 6.3-10.7 Hz, mean
# 8.0, in seven runs against 8.9-14.5, mean 11.2, in seven of this code, interleaved; in one pair
# its worker spent 24 % of its time in the kernel (page faults) against 10 %. Not understood, and
# the host's speed varies by 2x: reverted to the code the node's goals were measured with.)
_PACKED_WEIGHTS = WeakIdKeyDictionary()


def _onednn_weight(
    weight: Tensor,
    w4: Tensor,
    padding: list[int],
    stride: list[int],
    dilation: list[int],
    groups: int,
    input_shape,
) -> Tensor:
    """``w4`` (``weight`` as OIHW) in oneDNN's layout for an input of ``input_shape``, cached."""
    key = (weight._version, weight.data_ptr(), tuple(input_shape))
    hit = _PACKED_WEIGHTS.get(weight)
    if hit is None or hit[0] != key:
        packed = torch.ops.mkldnn._reorder_convolution_weight(
            w4.contiguous(), padding, stride, dilation, groups, list(input_shape)
        )
        hit = _PACKED_WEIGHTS[weight] = (key, packed)
    return hit[1]


def _fused_conv(
    x: Tensor,
    weight: Tensor,
    bias: Tensor | None,
    padding: list[int],
    stride: list[int],
    dilation: list[int],
    groups: int,
    activation: str = "",
    other: Tensor | None = None,
) -> Tensor:
    """``activation(conv2d(x) + bias)``, or ``conv2d(x) + bias + other`` for a residual: one
    oneDNN call on CPU in fp32, the plain ops elsewhere. ``weight`` OIHW, or (O, I) for a 1x1
    convolution (``_PointwiseConv``'s); ``activation`` a TFLite activation name, "" for none."""
    w = weight if weight.dim() == 4 else weight[:, :, None, None]
    b = None if bias is None else bias.reshape(-1)
    if _onednn_usable(x, w):
        w = _onednn_weight(weight, w, padding, stride, dilation, groups, x.shape)
        if other is not None:
            return torch.ops.mkldnn._convolution_pointwise.binary(
                x, other, w, b, padding, stride, dilation, groups, "add", None, None, [], None
            )
        attr, scalars = _POST_OPS[activation] if activation else ("none", [])
        algorithm = "" if activation else None
        return torch.ops.mkldnn._convolution_pointwise(
            x, w, b, padding, stride, dilation, groups, attr, scalars, algorithm
        )
    y = F.conv2d(x, w, b, stride, padding, dilation, groups)
    if other is not None:
        return y + other
    return _ACTIVATION_FNS[activation](y) if activation else y


def _conv_geometry(mod: nn.Module) -> tuple[list[int], list[int], list[int], int] | None:
    if isinstance(mod, _PointwiseConv):
        return [0, 0], [1, 1], [1, 1], 1
    if isinstance(mod, nn.Conv2d) and isinstance(mod.padding, tuple):
        return list(mod.padding), list(mod.stride), list(mod.dilation), mod.groups
    return None


def fuse_conv_epilogues(gm: fx.GraphModule, example: Tensor) -> dict[str, int]:
    """Rewrite ``gm`` (in place) so that each convolution runs with its activation, or with the
    residual ADD that is its only use, as one ``_fused_conv`` node. Parameters stay where they
    are (same ``state_dict``). ``example``: an input, to check the ADD's operands have one shape.
    Returns how many convolutions got an activation, a residual, or nothing to fuse."""
    from torch.fx.passes.shape_prop import ShapeProp

    with torch.no_grad():
        ShapeProp(gm).propagate(example)
    g = gm.graph
    counts = {"activation": 0, "residual": 0, "alone": 0}
    for node in list(g.nodes):
        mod = gm.get_submodule(node.target) if node.op == "call_module" else None
        geometry = _conv_geometry(mod) if mod is not None else None
        if geometry is None:
            continue
        users = list(node.users)
        use = users[0] if len(users) == 1 else None
        activation, other, absorbed = "", None, None
        if use is not None and use.op == "call_function" and use.target in _ACTIVATION_NAMES:
            activation, absorbed = _ACTIVATION_NAMES[use.target], use
        elif use is not None and use.op == "call_function" and use.target is operator.add:
            candidate = use.args[1] if use.args[0] is node else use.args[0]
            same = (
                isinstance(candidate, fx.Node)
                and candidate is not node
                and "tensor_meta" in candidate.meta
                and candidate.meta["tensor_meta"].shape == node.meta["tensor_meta"].shape
            )
            if same:
                other, absorbed = candidate, use
        with g.inserting_before(absorbed or node):
            weight = g.get_attr(f"{node.target}.weight")
            bias = g.get_attr(f"{node.target}.bias") if mod.bias is not None else None
            fused = g.call_function(_fused_conv, (node.args[0], weight, bias, *geometry, activation, other))
        (absorbed or node).replace_all_uses_with(fused)
        if absorbed is not None:
            g.erase_node(absorbed)
        g.erase_node(node)
        counts["activation" if activation else "residual" if other is not None else "alone"] += 1
    g.lint()
    gm.recompile()
    return counts


# The whole graph compiled by oneDNN Graph (CPU, fp32 inference)
# --------------------------------------------------------------------------------------------
# Even fused, each convolution run as its own oneDNN call costs ~65 us beyond its kernel
# (descriptors and wrappers built per call, output allocation): 5.4 of the landmark model's 16 ms
# of convolution at batch 1 on 2 cores, for ~80 convolutions, where XNNPACK runs a prepared plan.
# TorchScript's oneDNN Graph fuser (``torch.jit.enable_onednn_fusion``) compiles the traced graph's
# convolutions with their bias, activation and residual add into partitions once per input shape,
# then runs them without that cost. TorchScript is deprecated in PyTorch 2.x and inductor
# (``torch.compile``) was slower here, so it is used with a way out: each compiled graph is
# checked against the eager one, and any failure (a PyTorch without the fuser, a trace or compile
# error, outputs that differ) warns and leaves that module on the eager path, which is correct.
# Two facts of torch 2.13 shape the cache: a compiled graph's memory is not returned when it is
# dropped (20-50 MB a compile, measured by compiling and deleting in a loop), so compiled graphs
# are never dropped or rebuilt, only a few shapes are compiled, and changed weights leave the
# module eager; and in-place hardtanh_ in a traced graph crashes the fuser (hence _relu6).
class OneDNNGraphCache:
    """The module's graph traced, frozen and compiled by oneDNN Graph for up to ``capacity`` input
    (shape, strides) signatures, each compiled at its ``compile_after``-th call (a shape met once,
    such as an odd number of candidate crops, stays eager) and kept for the module's life; other
    shapes run the eager graph. Used for CPU fp32 inputs outside autocast when no gradient is
    needed (``applies``).

    Compiling takes ~1 s (a trace, a freeze, three runs: the profiling executor compiles on the
    third), then the compiled graph is compared once with the eager one on a random input:
    relative error (``max|a - b| / max(max|b|, 1)`` per output) above ``rtol`` warns and leaves the
    module eager. So does a change of the weights after compiling (``load_state_dict``, in-place
    edits, ``.to()``): the compiled graphs hold them frozen.
    """

    def __init__(self, capacity: int = 2, compile_after: int = 2, rtol: float = 1e-3):
        self.capacity = capacity
        self.compile_after = compile_after
        self.rtol = rtol
        self.compiled: dict[tuple, torch.jit.ScriptModule] = {}
        self.calls: dict[tuple, int] = {}  # calls per signature not compiled (bounded)
        # The parameters compiled in and their (version, storage) then; the list is kept because
        # net.parameters() walks the modules (0.2 ms a call); replacing parameters objects
        # (load_state_dict(assign=True)) is caught by TFLiteModule's load hook (weights_replaced).
        self.params: list[nn.Parameter] = []
        self.weights: tuple | None = None
        self.disabled: str | None = None  # why the module runs eager, once it must

    def applies(self, net: nn.Module, x: Tensor) -> bool:
        return (
            self.disabled is None
            and x.device.type == "cpu"
            and x.dtype == torch.float32
            and torch.backends.mkldnn.is_available()
            and hasattr(torch.jit, "enable_onednn_fusion")
            and not torch.is_autocast_enabled("cpu")
            and not (torch.is_grad_enabled() and (x.requires_grad or _any_requires_grad(net)))
        )

    def __call__(self, net: nn.Module, x: Tensor) -> dict[str, Tensor]:
        """``net(x)``, through the compiled graph of ``x``'s signature where there is one."""
        if self.weights is not None and _weights_signature(self.params) != self.weights:
            return self._disable(net, x, "the weights changed after the graph was compiled")
        key = (tuple(x.shape), x.stride())
        compiled = self.compiled.get(key)
        if compiled is None:
            if len(self.compiled) >= self.capacity:
                return net(x)
            if len(self.calls) < 64 or key in self.calls:
                self.calls[key] = self.calls.get(key, 0) + 1
            if self.calls.get(key, 0) < self.compile_after:
                return net(x)
            try:
                compiled = self._compile(net, x)
            except Exception as e:  # noqa: BLE001 - any failure of the fuser: eager from here on
                return self._disable(net, x, f"compilation failed ({type(e).__name__}: {e})")
            self.compiled[key] = compiled
            self.params = list(net.parameters())
            self.weights = _weights_signature(self.params)
            del self.calls[key]
        with _onednn_fusion():
            return compiled(x)

    def weights_replaced(self) -> None:
        """The module's parameters were loaded or replaced: the compiled graphs are stale."""
        if self.compiled:
            self.weights = ("replaced",)

    def _disable(self, net: nn.Module, x: Tensor, why: str) -> dict[str, Tensor]:
        self.disabled = why
        warnings.warn(f"oneDNN Graph: {why}; running the eager graph", RuntimeWarning, stacklevel=4)
        return net(x)

    def _compile(self, net: nn.Module, x: Tensor) -> torch.jit.ScriptModule:
        with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
            # torch.jit.trace / freeze warn that TorchScript is deprecated (see above).
            warnings.simplefilter("ignore", DeprecationWarning)
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            generator = torch.Generator().manual_seed(0)
            example = torch.empty_strided(tuple(x.shape), x.stride(), dtype=x.dtype)
            example.copy_(torch.rand(tuple(x.shape), generator=generator, dtype=x.dtype))
            traced = torch.jit.trace(net.eval(), example, strict=False, check_trace=False)
            compiled = torch.jit.freeze(traced)
            with _onednn_fusion():
                for _ in range(3):  # profiled twice, compiled on the third run
                    got = compiled(example)
            want = net(example)
        errors = {
            k: float((got[k] - v).abs().max()) / max(float(v.abs().max()), 1.0) for k, v in want.items()
        }
        worst = max(errors, key=errors.get)
        if not errors[worst] <= self.rtol:  # also NaN
            raise RuntimeError(f"its outputs differ from the eager graph's: {worst} by {errors[worst]:.2e}")
        return compiled

    def __deepcopy__(self, memo) -> OneDNNGraphCache:
        return OneDNNGraphCache(self.capacity, self.compile_after, self.rtol)  # nothing compiled yet

    def __getstate__(self) -> dict:
        return vars(OneDNNGraphCache(self.capacity, self.compile_after, self.rtol))


def _weights_signature(params: list[nn.Parameter]) -> tuple:
    return tuple((p._version, p.data_ptr()) for p in params)


def _any_requires_grad(net: nn.Module) -> bool:
    return any(p.requires_grad for p in net.parameters())


@contextlib.contextmanager
def _onednn_fusion():
    """oneDNN Graph fusion on (a global TorchScript setting) for the duration, then as it was."""
    before = torch.jit.onednn_fusion_enabled()
    torch.jit.enable_onednn_fusion(True)
    try:
        yield
    finally:
        torch.jit.enable_onednn_fusion(before)


def build_tflite_module(
    graph: TFLiteGraph,
    *,
    input_scale: float = 1.0,
    input_offset: float = 0.0,
    memory_format: torch.memory_format = torch.channels_last,
    fuse: bool = True,
    outputs: Sequence[str] | None = None,
    onednn_graph: bool = True,
) -> TFLiteModule:
    """The :class:`TFLiteModule` of a parsed graph (see the module docstring); ``fuse``: with
    each convolution's activation or residual add in the same call (``fuse_conv_epilogues``);
    ``outputs``: the output tensor names to compute (default all; ``ValueError`` for others);
    ``onednn_graph``: CPU fp32 inference through the whole graph compiled by oneDNN Graph
    (:class:`OneDNNGraphCache`), the eager graph otherwise."""
    selected = _output_tensors(graph, outputs)
    gm, in_shape = _Builder(graph, memory_format).build()
    _finish_outputs(gm, graph, selected)
    if fuse:
        fuse_conv_epilogues(gm, torch.zeros(1, *in_shape).contiguous(memory_format=memory_format))
    shapes = {}
    for k in selected:
        t = graph.tensors[k]
        shapes[t.name] = (t.shape[0], t.shape[3], t.shape[1], t.shape[2]) if len(t.shape) == 4 else t.shape
    module = TFLiteModule(
        gm,
        input_shape=in_shape,
        output_names=[graph.tensors[k].name for k in selected],
        output_shapes=shapes,
        sha256=graph.sha256,
        source=graph.path,
        input_scale=input_scale,
        input_offset=input_offset,
        memory_format=memory_format,
    )
    if onednn_graph:
        module.onednn_graph = OneDNNGraphCache()
    return module.eval().requires_grad_(False)


def load_tflite(
    path: str | os.PathLike,
    *,
    input_scale: float = 1.0,
    input_offset: float = 0.0,
    memory_format: torch.memory_format = torch.channels_last,
    fuse: bool = True,
    outputs: Sequence[str] | None = None,
    onednn_graph: bool = True,
) -> TFLiteModule:
    """Read and convert a ``.tflite`` file: ``build_tflite_module(read_tflite(path), ...)``."""
    return build_tflite_module(
        read_tflite(path),
        input_scale=input_scale,
        input_offset=input_offset,
        memory_format=memory_format,
        fuse=fuse,
        outputs=outputs,
        onednn_graph=onednn_graph,
    )
