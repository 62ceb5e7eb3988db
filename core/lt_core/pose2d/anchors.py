"""SSD anchors of the BlazePose person detector, as MediaPipe's ``SsdAnchorsCalculator`` makes them.

The options are those of the ``SsdAnchorsCalculator`` node in
``mediapipe/modules/pose_detection/pose_detection_cpu.pbtxt`` (the same in ``_gpu.pbtxt`` and in the
Tasks ``pose_detector_graph.cc``): ``num_layers: 5``, ``strides: 8, 16, 32, 32, 32``,
``min_scale: 0.1484375``, ``max_scale: 0.75``, ``input_size: 224 x 224``, ``anchor_offset_x/y: 0.5``,
``aspect_ratios: 1.0``, ``fixed_anchor_size: true``; ``interpolated_scale_aspect_ratio`` keeps its
proto default 1.0 and ``reduce_boxes_in_lowest_layer`` its default false.

What the generator does (``SsdAnchorsCalculator::GenerateAnchors``):

- consecutive layers with the same stride are merged into one feature map whose cells carry the
  anchors of all of them (the three stride-32 layers make one 7 x 7 map);
- each merged layer contributes, per cell, one anchor per aspect ratio plus one "interpolated" anchor
  (aspect ``interpolated_scale_aspect_ratio``, scale sqrt(scale_i * scale_{i+1})) because that
  option is > 0: 2 anchors per cell for strides 8 and 16, 3 x 2 = 6 for the merged stride 32;
- a cell (x, y) of a ceil(224 / stride)-sized map has centre ((x + 0.5) / fm_w, (y + 0.5) / fm_h),
  in normalised input coordinates; the order is row-major over cells, anchors innermost;
- with ``fixed_anchor_size`` every anchor's w = h = 1, so the regressed box and keypoint offsets
  (divided by the 224 scale in decoding) are simply added to the cell centre.

Counts: 28 * 28 * 2 = 1568 (stride 8), 14 * 14 * 2 = 392 (stride 16), 7 * 7 * 6 = 294 (stride 32):
2254 anchors, the ``num_boxes: 2254`` of the ``TensorsToDetectionsCalculator`` node.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

# SsdAnchorsCalculatorOptions of pose_detection_cpu.pbtxt (and the Tasks PoseDetectorGraph).
POSE_DETECTOR_INPUT_SIZE = 224
POSE_DETECTOR_STRIDES = (8, 16, 32, 32, 32)
POSE_DETECTOR_MIN_SCALE = 0.1484375
POSE_DETECTOR_MAX_SCALE = 0.75
POSE_DETECTOR_NUM_ANCHORS = 2254  # TensorsToDetectionsCalculatorOptions.num_boxes

__all__ = [
    "POSE_DETECTOR_INPUT_SIZE",
    "POSE_DETECTOR_MAX_SCALE",
    "POSE_DETECTOR_MIN_SCALE",
    "POSE_DETECTOR_NUM_ANCHORS",
    "POSE_DETECTOR_STRIDES",
    "anchor_layer_counts",
    "ssd_anchors",
]


def _scale(min_scale: float, max_scale: float, stride_index: int, num_strides: int) -> float:
    """``CalculateScale``: linear in the layer index from min_scale to max_scale."""
    if num_strides == 1:
        return (min_scale + max_scale) * 0.5
    return min_scale + (max_scale - min_scale) * stride_index / (num_strides - 1.0)


def _merged_layers(strides: Sequence[int]) -> list[tuple[int, list[int]]]:
    """[(stride, [layer ids])] with consecutive equal strides merged, as the generator's loop does."""
    merged: list[tuple[int, list[int]]] = []
    for layer_id, stride in enumerate(strides):
        if merged and merged[-1][0] == stride:
            merged[-1][1].append(layer_id)
        else:
            merged.append((stride, [layer_id]))
    return merged


def _layer_anchor_shapes(
    layer_ids: list[int],
    num_strides: int,
    min_scale: float,
    max_scale: float,
    aspect_ratios: Sequence[float],
    interpolated_scale_aspect_ratio: float,
    reduce_boxes_in_lowest_layer: bool,
) -> list[tuple[float, float]]:
    """[(w, h)] of the anchors of one merged layer, in the generator's order."""
    ratios: list[float] = []
    scales: list[float] = []
    for layer_id in layer_ids:
        scale = _scale(min_scale, max_scale, layer_id, num_strides)
        if layer_id == 0 and reduce_boxes_in_lowest_layer:
            ratios += [1.0, 2.0, 0.5]
            scales += [0.1, scale, scale]
            continue
        for ratio in aspect_ratios:
            ratios.append(float(ratio))
            scales.append(scale)
        if interpolated_scale_aspect_ratio > 0.0:
            last = layer_id == num_strides - 1
            scale_next = 1.0 if last else _scale(min_scale, max_scale, layer_id + 1, num_strides)
            scales.append(math.sqrt(scale * scale_next))
            ratios.append(interpolated_scale_aspect_ratio)
    return [(s * math.sqrt(r), s / math.sqrt(r)) for s, r in zip(scales, ratios)]


def anchor_layer_counts(
    input_size: int | tuple[int, int] = POSE_DETECTOR_INPUT_SIZE,
    strides: Sequence[int] = POSE_DETECTOR_STRIDES,
    anchors_per_cell: Sequence[int] | None = None,
) -> list[tuple[int, int, int, int]]:
    """Per merged layer: (stride, feature map height, width, anchors per cell).

    ``anchors_per_cell`` defaults to the pose detector's: 2 per merged layer (aspect ratio 1 plus the
    interpolated anchor), times the number of layers merged.
    """
    h, w = (input_size, input_size) if isinstance(input_size, int) else input_size
    out = []
    for i, (stride, ids) in enumerate(_merged_layers(strides)):
        per_cell = 2 * len(ids) if anchors_per_cell is None else anchors_per_cell[i]
        out.append((stride, math.ceil(h / stride), math.ceil(w / stride), per_cell))
    return out


def ssd_anchors(
    input_size: int | tuple[int, int] = POSE_DETECTOR_INPUT_SIZE,
    strides: Sequence[int] = POSE_DETECTOR_STRIDES,
    min_scale: float = POSE_DETECTOR_MIN_SCALE,
    max_scale: float = POSE_DETECTOR_MAX_SCALE,
    anchor_offset: tuple[float, float] = (0.5, 0.5),
    aspect_ratios: Sequence[float] = (1.0,),
    interpolated_scale_aspect_ratio: float = 1.0,
    fixed_anchor_size: bool = True,
    reduce_boxes_in_lowest_layer: bool = False,
    *,
    dtype: torch.dtype = torch.float32,
    device=None,
) -> Tensor:
    """SSD anchors as ``SsdAnchorsCalculator`` generates them (non-multiscale mode).

    The defaults are the BlazePose detector's options; ``input_size`` is an int or (height, width).

    Returns:
        (N, 4) tensor of (x_center, y_center, w, h) in normalised input coordinates ([0, 1]);
        N = 2254 for the defaults. With ``fixed_anchor_size`` w = h = 1.
    """
    h, w = (input_size, input_size) if isinstance(input_size, int) else input_size
    layers = []
    for stride, ids in _merged_layers(strides):
        shapes = _layer_anchor_shapes(
            ids,
            len(strides),
            min_scale,
            max_scale,
            aspect_ratios,
            interpolated_scale_aspect_ratio,
            reduce_boxes_in_lowest_layer,
        )
        fm_h, fm_w = math.ceil(h / stride), math.ceil(w / stride)
        # The generator computes centres in float32 as (x + offset) * 1.0f / fm_w.
        ys = (torch.arange(fm_h, dtype=torch.float32) + anchor_offset[1]) / fm_h
        xs = (torch.arange(fm_w, dtype=torch.float32) + anchor_offset[0]) / fm_w
        cy, cx = torch.meshgrid(ys, xs, indexing="ij")  # row-major: y outer, x inner
        n = len(shapes)
        centres = torch.stack([cx, cy], -1).reshape(-1, 1, 2).expand(-1, n, 2)
        if fixed_anchor_size:
            sizes = torch.ones(n, 2)
        else:
            sizes = torch.tensor(shapes, dtype=torch.float32)
        sizes = sizes.expand(centres.shape[0], n, 2)
        layers.append(torch.cat([centres, sizes], -1).reshape(-1, 4))
    return torch.cat(layers).to(dtype=dtype, device=device)
