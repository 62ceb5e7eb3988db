"""Tests of lt_core.pose2d: BlazePose pre- and post-processing (pure functions, no model weights)."""

import math

import numpy as np
import pytest
import torch

from lt_core import skeleton
from lt_core.pose2d import (
    BLAZEPOSE_LANDMARK_NAMES,
    Detections,
    anchor_layer_counts,
    blazepose_to_h36m,
    box_iou,
    crop_rois,
    decode_detections,
    decode_landmarks,
    detection_to_roi,
    detections_to_rois,
    image_to_input,
    landmarks_to_roi,
    letterbox_padding,
    letterbox_roi,
    postprocess_detections,
    project_landmarks,
    refine_landmarks_from_heatmap,
    remove_letterbox,
    roi_affine,
    ssd_anchors,
    transform_points,
    transform_rect,
    weighted_nms,
)
from lt_core.pose2d.joints import HEAD_TOP_FACE_RATIO, SPINE_FRACTION

D = torch.float64


def close(actual, expected, atol=1e-9):
    """torch.allclose of a tensor with a (nested) list or tensor of expected values."""
    return torch.allclose(actual.to(D), torch.as_tensor(expected, dtype=D), rtol=0, atol=atol)


# --- anchors ---------------------------------------------------------------------------------------


def test_anchor_count_and_layers():
    anchors = ssd_anchors()
    assert anchors.shape == (2254, 4)
    assert anchor_layer_counts() == [(8, 28, 28, 2), (16, 14, 14, 2), (32, 7, 7, 6)]
    assert sum(h * w * n for _, h, w, n in anchor_layer_counts()) == 2254
    assert torch.all(anchors[:, 2:] == 1.0)  # fixed_anchor_size


@pytest.mark.parametrize(
    "index,expected",
    [
        (0, (0.5 / 28, 0.5 / 28)),
        (1, (0.5 / 28, 0.5 / 28)),  # two anchors per stride-8 cell
        (2, (1.5 / 28, 0.5 / 28)),  # x runs fastest
        (56, (0.5 / 28, 1.5 / 28)),  # second row: 28 cells x 2 anchors later
        (1567, (27.5 / 28, 27.5 / 28)),
        (1568, (0.5 / 14, 0.5 / 14)),  # stride 16 starts
        (1959, (13.5 / 14, 13.5 / 14)),
        (1960, (0.5 / 7, 0.5 / 7)),  # the merged stride-32 layers: 6 anchors per cell
        (1965, (0.5 / 7, 0.5 / 7)),
        (1966, (1.5 / 7, 0.5 / 7)),
        (2253, (6.5 / 7, 6.5 / 7)),
    ],
)
def test_anchor_values(index, expected):
    anchors = ssd_anchors(dtype=D)
    assert anchors[index, :2].tolist() == pytest.approx(expected, abs=1e-7)


def test_anchor_sizes_when_not_fixed():
    # CalculateScale: 0.1484375 + 0.6015625 * i / 4; the interpolated anchor has sqrt(s_i s_{i+1}).
    scales = [0.1484375 + 0.6015625 * i / 4 for i in range(5)]
    anchors = ssd_anchors(fixed_anchor_size=False, dtype=D)
    assert anchors[0, 2:].tolist() == pytest.approx([scales[0]] * 2)
    assert anchors[1, 2:].tolist() == pytest.approx([math.sqrt(scales[0] * scales[1])] * 2)
    expected = [scales[2], math.sqrt(scales[2] * scales[3]), scales[3]]
    expected += [math.sqrt(scales[3] * scales[4]), scales[4], 1.0 * math.sqrt(scales[4])]  # last: next = 1
    assert anchors[1960:1966, 2].tolist() == pytest.approx(expected)


# --- letterbox and input ---------------------------------------------------------------------------


@pytest.mark.parametrize("hw", [(480, 640), (640, 480), (300, 300)])
def test_letterbox_round_trip(hw):
    h, w = hw
    roi, pad = letterbox_roi(hw, 224, dtype=D)
    side = max(h, w)
    assert roi.tolist() == pytest.approx([w / 2, h / 2, side, side, 0.0])
    left, top = (side - w) / 2 / side, (side - h) / 2 / side
    assert pad.tolist() == pytest.approx([left, top, left, top])
    assert letterbox_padding(hw) == pytest.approx((left, top, left, top))
    m, m_inv = roi_affine(roi, 224)
    corners = torch.tensor([[0.0, 0.0], [w, h]], dtype=D)
    assert close(transform_points(m, corners), [[224 * left, 224 * top], [224 * (1 - left), 224 * (1 - top)]])
    pts = torch.rand(20, 2, dtype=D, generator=torch.Generator().manual_seed(0)) * torch.tensor([w, h])
    assert torch.allclose(transform_points(m_inv, transform_points(m, pts)), pts, atol=1e-9)
    # MediaPipe's DetectionLetterboxRemovalCalculator (on normalised coordinates) is the same map.
    inp = transform_points(m, pts) / 224
    det = Detections(torch.cat([inp, inp], -1), inp[:, None], torch.ones(20, dtype=D))
    back = remove_letterbox(det, pad).keypoints[:, 0] * torch.tensor([w, h], dtype=D)
    assert torch.allclose(back, pts, atol=1e-9)


def test_letterbox_image_and_input_range():
    image = np.full((60, 80, 3), 255, np.uint8)
    roi, _ = letterbox_roi((60, 80), 224)
    (inp,) = crop_rois(image, roi[None], 224, border="zero")
    assert inp.shape == (224, 224, 3)
    # 60 / 80 * 224 = 168 rows of image between two 28-row black bands.
    # MediaPipe's OpenCV converter maps the ROI's corners onto the tensor's corners and cv2 samples at
    # integer pixel positions, so the last rows / columns (and the first rows, from the padding) blend
    # the image with the zero border.
    assert (inp[:25] == 0).all() and (inp[-25:] == 0).all() and (inp[29:193, :221] == 255).all()
    assert 0 < inp[100, 223, 0] < 255
    assert 0 < inp[27, 0, 0] < 255
    det_in = image_to_input(inp[None])
    assert det_in.shape == (1, 3, 224, 224) and det_in.dtype == torch.float32
    assert det_in.min() == -1.0 and det_in.max() == 1.0
    lm_in = image_to_input(inp[None], (0.0, 1.0), channels_last=True)
    assert lm_in.shape == (1, 224, 224, 3) and lm_in.min() == 0.0 and lm_in.max() == 1.0
    assert image_to_input(np.array([[[128, 0, 255]]], np.uint8)).flatten().tolist() == pytest.approx(
        [128 / 255 * 2 - 1, -1.0, 1.0], abs=1e-6
    )


# --- detection decoding and NMS --------------------------------------------------------------------


def test_decode_hand_made_raw_tensor():
    anchors = ssd_anchors(dtype=D)
    i = 1568 + (3 * 14 + 5) * 2  # stride 16, row 3, column 5
    ax, ay = 5.5 / 14, 3.5 / 14
    assert anchors[i, :2].tolist() == pytest.approx([ax, ay])
    raw_boxes = torch.zeros(2, 2254, 12, dtype=D)
    raw_scores = torch.full((2, 2254, 1), -50.0, dtype=D)
    # Box centre 0.1 right and 0.05 below the anchor, 0.3 x 0.6 in size; keypoints at known offsets.
    offsets = torch.tensor([[0.0, 0.2], [0.0, -0.25], [0.02, -0.1], [0.02, -0.2]], dtype=D)
    raw_boxes[1, i, :4] = torch.tensor([0.1, 0.05, 0.3, 0.6]) * 224
    raw_boxes[1, i, 4:] = offsets.flatten() * 224
    raw_scores[1, i, 0] = 2.0
    raw_scores[0, 7, 0] = 1000.0  # clipped at 100 before the sigmoid
    boxes, kps, scores = decode_detections(raw_boxes, raw_scores, anchors)
    assert boxes.shape == (2, 2254, 4) and kps.shape == (2, 2254, 4, 2) and scores.shape == (2, 2254)
    cx, cy = ax + 0.1, ay + 0.05
    assert close(boxes[1, i], [cx - 0.15, cy - 0.3, cx + 0.15, cy + 0.3], atol=1e-6)
    assert close(kps[1, i], offsets + torch.tensor([ax, ay], dtype=D), atol=1e-6)
    assert scores[1, i].item() == pytest.approx(1 / (1 + math.exp(-2.0)))
    assert scores[0, 7].item() == pytest.approx(1 / (1 + math.exp(-100.0)))
    # Zero regressors decode to the anchor centre (w = h = 0).
    assert boxes[0, 0].tolist() == pytest.approx([0.5 / 28, 0.5 / 28, 0.5 / 28, 0.5 / 28])

    dets = postprocess_detections(raw_boxes, raw_scores, anchors)
    assert len(dets) == 2 and len(dets[1]) == 1 and len(dets[0]) == 1
    assert dets[1].boxes[0].tolist() == pytest.approx(boxes[1, i].tolist())
    assert dets[0].scores.tolist() == pytest.approx([1.0])


def _box(cx, cy, w, h):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def test_box_iou():
    a = torch.tensor(_box(0.5, 0.5, 0.2, 0.2), dtype=D)
    others = torch.tensor(
        [_box(0.5, 0.5, 0.2, 0.2), _box(0.6, 0.5, 0.2, 0.2), _box(0.9, 0.9, 0.1, 0.1)], dtype=D
    )
    assert box_iou(a, others).tolist() == pytest.approx([1.0, 0.02 / 0.06, 0.0])


def test_weighted_nms_merges_duplicates_and_keeps_people():
    boxes = torch.tensor(
        [
            _box(0.30, 0.50, 0.20, 0.60),  # person A
            _box(0.80, 0.50, 0.20, 0.60),  # person B, far from A
            _box(0.32, 0.52, 0.20, 0.60),  # duplicate of A
            _box(0.30, 0.50, 0.20, 0.60),  # below min score: dropped before NMS
            _box(0.80, 0.50, -0.20, 0.60),  # negative width: dropped
            _box(0.30 + 0.14, 0.50, 0.20, 0.60),  # overlaps A with IoU 0.6 / 3.4 < 0.3: a third person
        ],
        dtype=D,
    )
    kps = torch.rand(6, 4, 2, dtype=D, generator=torch.Generator().manual_seed(3))
    scores = torch.tensor([0.9, 0.8, 0.6, 0.4, 0.95, 0.55], dtype=D)
    out = weighted_nms(boxes, kps, scores)
    assert len(out) == 3
    assert out.scores.tolist() == pytest.approx([0.9, 0.8, 0.55])  # sorted, the best one's score kept
    w = torch.tensor([0.9, 0.6], dtype=D)
    assert out.boxes[0].tolist() == pytest.approx(((boxes[[0, 2]] * w[:, None]).sum(0) / 1.5).tolist())
    assert close(out.keypoints[0], (kps[[0, 2]] * w[:, None, None]).sum(0) / 1.5)
    assert out.boxes[1].tolist() == pytest.approx(boxes[1].tolist())
    assert close(out.keypoints[2], kps[5])
    # max_num_detections, and a lower suppression threshold that merges the third person into A.
    assert len(weighted_nms(boxes, kps, scores, max_num_detections=1)) == 1
    merged = weighted_nms(boxes, kps, scores, min_suppression_threshold=0.1)
    assert len(merged) == 2 and merged.scores.tolist() == pytest.approx([0.9, 0.8])
    # Nothing above the score threshold.
    empty = weighted_nms(boxes, kps, scores * 0.1)
    assert len(empty) == 0 and empty.boxes.shape == (0, 4) and empty.keypoints.shape == (0, 4, 2)


# --- ROIs ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "head_dir,rotation",
    [
        ((0, -1), 0.0),
        ((1, 0), math.pi / 2),
        ((-1, 0), -math.pi / 2),
        ((0, 1), -math.pi),
        ((1, -1), math.pi / 4),
    ],
)
def test_detection_to_roi(head_dir, rotation):
    hip = torch.tensor([300.0, 400.0], dtype=D)
    end = hip + 150.0 * torch.tensor(head_dir, dtype=D) / math.hypot(*head_dir)
    kps = torch.stack([hip, end, hip + 1, hip + 2])  # keypoints 2, 3 are not used
    roi = detection_to_roi(kps)
    # centre = hip centre; side = 1.25 (RectTransformation scale) x 2 |kp1 - kp0| (AlignmentPoints).
    assert roi.tolist() == pytest.approx([300.0, 400.0, 375.0, 375.0, rotation])
    # In the crop the body is upright: kp1 straight above the centre, at 0.4 of the side (1 / 2.5).
    m, _ = roi_affine(roi, 256)
    assert close(transform_points(m, kps[:2]), [[128.0, 128.0], [128.0, 128 - 256 / 2.5]])


def test_roi_batched_non_square_image_and_landmarks_to_roi():
    # Normalised detection keypoints of a 640 x 360 image: the ROI is computed in pixels.
    size = torch.tensor([640.0, 360.0], dtype=D)
    kps = torch.tensor([[[0.5, 0.5], [0.5, 0.1]], [[0.2, 0.6], [0.3, 0.6]]], dtype=D) * size
    rois = detection_to_roi(kps)
    assert rois.shape == (2, 5)
    assert rois[0].tolist() == pytest.approx([320.0, 180.0, 360.0, 360.0, 0.0])
    assert rois[1].tolist() == pytest.approx([128.0, 216.0, 160.0, 160.0, math.pi / 2])
    det = Detections(torch.zeros(2, 4, dtype=D), kps / size, torch.ones(2, dtype=D))
    assert torch.allclose(detections_to_rois(det, (360, 640)), rois)
    landmarks = torch.zeros(2, 39, 3, dtype=D)
    landmarks[:, 33, :2], landmarks[:, 34, :2] = kps[:, 0], kps[:, 1]
    assert torch.allclose(landmarks_to_roi(landmarks), rois)
    assert torch.allclose(landmarks_to_roi(landmarks[:, 33:35], 0, 1), rois)


def test_transform_rect_shift_follows_rotation():
    roi = torch.tensor([100.0, 100.0, 40.0, 20.0, math.pi / 2], dtype=D)
    out = transform_rect(roi, scale=1.5, shift=(0.0, -0.5), square_long=True)
    # RectTransformationCalculator: the y shift (-0.5 of height 20) along the rotated y axis, which
    # points to -x in the image; then square to the long side (40) and scale.
    assert out.tolist() == pytest.approx([110.0, 100.0, 60.0, 60.0, math.pi / 2])


def test_roi_affine_round_trip_and_mediapipe_matrix():
    g = torch.Generator().manual_seed(5)
    n = 8
    rois = torch.stack(
        [
            torch.rand(n, generator=g, dtype=D) * 600,
            torch.rand(n, generator=g, dtype=D) * 400,
            50 + torch.rand(n, generator=g, dtype=D) * 300,
            50 + torch.rand(n, generator=g, dtype=D) * 300,
            (torch.rand(n, generator=g, dtype=D) * 2 - 1) * math.pi,
        ],
        -1,
    )
    m, m_inv = roi_affine(rois, 256)
    crop_pts = torch.rand(n, 10, 2, generator=g, dtype=D) * 256
    image_pts = transform_points(m_inv, crop_pts)
    assert torch.allclose(transform_points(m, image_pts), crop_pts, atol=1e-9)
    # GetRotatedSubRectToRectTransformMatrix: normalised crop -> normalised image (image 640 x 480).
    iw, ih = 640.0, 480.0
    cx, cy, a, b, r = rois.unbind(-1)
    c, d = torch.cos(r), torch.sin(r)
    u, v = crop_pts[..., 0] / 256, crop_pts[..., 1] / 256
    mx = (
        (a * c / iw)[:, None] * u
        - (b * d / iw)[:, None] * v
        + ((-0.5 * a * c + 0.5 * b * d + cx) / iw)[:, None]
    )
    my = (
        (a * d / ih)[:, None] * u
        + (b * c / ih)[:, None] * v
        + ((-0.5 * b * c - 0.5 * a * d + cy) / ih)[:, None]
    )
    assert torch.allclose(image_pts, torch.stack([mx * iw, my * ih], -1), atol=1e-9)
    # LandmarkProjectionCalculator agrees on square ROIs.
    rois[:, 3] = rois[:, 2]
    _, m_inv = roi_affine(rois, 256)
    assert torch.allclose(
        project_landmarks(crop_pts / 256, rois), transform_points(m_inv, crop_pts), atol=1e-9
    )


def test_crop_rois_puts_image_points_where_the_affine_says():
    image = np.zeros((300, 400), np.float32)
    image[120, 250] = 1.0  # a single bright pixel
    roi = torch.tensor([[240.0, 150.0, 128.0, 128.0, 0.7]], dtype=D)
    crops = crop_rois(image, roi, 128, border="zero")
    assert crops.shape == (1, 128, 128)
    m, _ = roi_affine(roi, 128)
    expected = transform_points(m, torch.tensor([[[250.0, 120.0]]], dtype=D))[0, 0]
    # Scale 1: the bilinear spread of the pixel is centred on its mapped position.
    ys, xs = np.mgrid[:128, :128]
    w = crops[0] / crops[0].sum()
    assert float((w * xs).sum()) == pytest.approx(float(expected[0]), abs=0.05)
    assert float((w * ys).sum()) == pytest.approx(float(expected[1]), abs=0.05)
    # Replicate vs zero border outside the image.
    ones = np.ones((10, 10, 3), np.uint8)
    far = torch.tensor([[5.0, 5.0, 40.0, 40.0, 0.0]])
    assert crop_rois(ones, far, 16, border="replicate").min() == 1
    assert crop_rois(ones, far, 16, border="zero")[0, 0, 0, 0] == 0
    assert crop_rois(ones, far[:0], 16).shape == (0, 16, 16, 3)
    with pytest.raises(ValueError):
        crop_rois(ones, far, 16, border="reflect")


# --- landmarks -------------------------------------------------------------------------------------


def test_decode_landmarks():
    raw = torch.zeros(2, 39, 5, dtype=D)
    raw[1, 4] = torch.tensor([64.0, 192.0, -25.6, 0.0, 3.0])
    xyz, vis, pres = decode_landmarks(raw.flatten(1))
    assert xyz.shape == (2, 39, 3) and vis.shape == (2, 39) and pres.shape == (2, 39)
    assert xyz[1, 4].tolist() == pytest.approx([0.25, 0.75, -0.1])
    assert vis[1, 4].item() == pytest.approx(0.5) and pres[1, 4].item() == pytest.approx(
        1 / (1 + math.exp(-3))
    )


def _reference_refine(lms, hm_hwc, kernel, min_conf):
    """A direct port of RefineLandmarksFromHeatMap's loops (one example)."""
    hm_h, hm_w, _ = hm_hwc.shape
    out = lms.clone()
    off = (kernel - 1) // 2
    for i in range(lms.shape[0]):
        col, row = int(float(lms[i, 0]) * hm_w), int(float(lms[i, 1]) * hm_h)
        if col < 0 or col >= hm_w or row < 0 or row >= hm_h:
            continue
        s = wc = wr = mx = 0.0
        for r in range(max(0, row - off), min(hm_h, row + off + 1)):
            for c in range(max(0, col - off), min(hm_w, col + off + 1)):
                conf = 1 / (1 + math.exp(-float(hm_hwc[r, c, i])))
                s, mx, wc, wr = s + conf, max(mx, conf), wc + c * conf, wr + r * conf
        if mx >= min_conf and s > 0:
            out[i, 0], out[i, 1] = wc / hm_w / s, wr / hm_h / s
    return out


def test_refine_landmarks_from_heatmap():
    n = 39
    ys, xs = torch.meshgrid(torch.arange(64, dtype=D), torch.arange(64, dtype=D), indexing="ij")
    hm = torch.full((2, 64, 64, n), -20.0, dtype=D)  # HWC, the TFLite layout
    lms = torch.full((2, n, 3), 0.5, dtype=D)
    # 0: a sharp peak 2 cells right / up of the landmark's cell -> moved onto the peak.
    hm[0, 30, 20, 0] = 10.0
    lms[0, 0, :2] = torch.tensor([18.3 / 64, 32.6 / 64])
    # 1: a Gaussian (sigma 1.5 cells, peak confidence 0.9) centred on the landmark's cell: the
    # window is symmetric about the peak, so the landmark moves exactly onto it.
    gauss = (0.9 * torch.exp(-((xs - 40.0) ** 2 + (ys - 10.0) ** 2) / (2 * 1.5**2))).clamp(min=1e-12)
    hm[0, ..., 1] = torch.log(gauss / (1 - gauss))  # logits whose sigmoid is the Gaussian
    lms[0, 1, :2] = torch.tensor([40.7 / 64, 10.2 / 64])
    # 5: the same Gaussian seen from a window off its centre: compared with the loop reference below.
    hm[0, ..., 5] = hm[0, ..., 1]
    lms[0, 5, :2] = torch.tensor([42.5 / 64, 8.9 / 64])
    # 2: a weak heatmap (max sigmoid 0.27 < 0.5) -> not moved.
    hm[0, 30, 20, 2] = -1.0
    lms[0, 2, :2] = torch.tensor([19.5 / 64, 29.5 / 64])
    # 3: outside the heatmap -> not moved; 4: at the edge, slightly negative x truncates to column 0.
    hm[0, 5, 0, 3] = hm[0, 5, 1, 4] = 10.0
    lms[0, 3, :2] = torch.tensor([1.2, 0.1])
    lms[0, 4, :2] = torch.tensor([-0.005, 5.5 / 64])
    # Second example: a peak far outside the window is not seen.
    hm[1, 60, 60, 0] = 10.0
    out = refine_landmarks_from_heatmap(lms, hm)
    assert out.shape == lms.shape
    assert out[0, 0, :2].tolist() == pytest.approx([20 / 64, 30 / 64], abs=1e-7)
    assert out[0, 1, :2].tolist() == pytest.approx([40 / 64, 10 / 64], abs=1e-9)
    assert 40 / 64 < out[0, 5, 0].item() < 42 / 64 and 8 / 64 < out[0, 5, 1].item() < 10 / 64
    assert torch.equal(out[0, 2], lms[0, 2]) and torch.equal(out[0, 3], lms[0, 3])
    assert out[0, 4, :2].tolist() == pytest.approx([1 / 64, 5 / 64], abs=1e-7)
    assert torch.equal(out[1, 0], lms[1, 0])
    assert torch.equal(out[..., 2], lms[..., 2])  # z untouched
    for b in range(2):
        ref = _reference_refine(lms[b], hm[b], 7, 0.5)
        assert torch.allclose(out[b], ref, atol=1e-12)
    # The CHW layout gives the same; kernel size and threshold are honoured.
    assert torch.allclose(refine_landmarks_from_heatmap(lms, hm.permute(0, 3, 1, 2)), out)
    assert torch.equal(refine_landmarks_from_heatmap(lms, hm, min_confidence=1.0), lms)
    ref3 = _reference_refine(lms[0], hm[0], 3, 0.5)
    assert torch.allclose(refine_landmarks_from_heatmap(lms, hm, kernel_size=3)[0], ref3, atol=1e-12)
    with pytest.raises(ValueError):
        refine_landmarks_from_heatmap(lms[:, :3], torch.zeros(2, 3, 3, 3))


def test_project_landmarks_back_to_the_image():
    roi = torch.tensor([[200.0, 150.0, 100.0, 100.0, math.pi / 2]], dtype=D)
    lms = torch.tensor([[[0.5, 0.5, 0.1], [0.5, 0.0, 0.0], [1.0, 0.5, -0.2]]], dtype=D)
    out = project_landmarks(lms, roi)
    # Rotated 90 degrees: the crop's up (-y) is the image's +x, the crop's +x the image's +y.
    assert close(out[0], [[200.0, 150.0, 10.0], [250.0, 150.0, 0.0], [200.0, 200.0, -20.0]])
    assert project_landmarks(lms[..., :2], roi).shape == (1, 3, 2)


# --- 33 -> 17 joints -------------------------------------------------------------------------------


def test_blazepose_names():
    names = BLAZEPOSE_LANDMARK_NAMES
    assert len(names) == 33 and names[0] == "nose" and names[7:9] == ("left_ear", "right_ear")
    assert names[11:17] == (
        "left_shoulder",
        "right_shoulder",
        "left_elbow",
        "right_elbow",
        "left_wrist",
        "right_wrist",
    )
    assert names[23:29] == ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")
    assert names[31:] == ("left_foot_index", "right_foot_index")


def test_blazepose_to_h36m_mapping():
    g = torch.Generator().manual_seed(7)
    lms = torch.rand(2, 3, 33, 3, generator=g, dtype=D) * 100
    vis = torch.rand(2, 3, 33, generator=g, dtype=D)
    joints, conf = blazepose_to_h36m(lms, vis)
    assert joints.shape == (2, 3, 17, 3) and conf.shape == (2, 3, 17)
    bp = {n: i for i, n in enumerate(BLAZEPOSE_LANDMARK_NAMES)}
    j = {n: i for i, n in enumerate(skeleton.JOINT_NAMES)}
    direct = [n for n in skeleton.JOINT_NAMES if n in bp]
    assert len(direct) == 13
    for name in direct:
        assert torch.equal(joints[..., j[name], :], lms[..., bp[name], :]), name
        assert torch.equal(conf[..., j[name]], vis[..., bp[name]]), name
    # The same by index, in skeleton order (BlazePose lists the person's left first in each pair).
    expected = [28, 26, 24, 23, 25, 27, None, None, None, None, 16, 14, 12, 11, 13, 15, 0]
    for joint, landmark in enumerate(expected):
        if landmark is not None:
            assert torch.equal(joints[..., joint, :], lms[..., landmark, :]), skeleton.JOINT_NAMES[joint]

    def mid(a, b):
        return (lms[..., bp[a], :] + lms[..., bp[b], :]) / 2

    pelvis, thorax = mid("left_hip", "right_hip"), mid("left_shoulder", "right_shoulder")
    assert torch.allclose(joints[..., j["pelvis"], :], pelvis)
    assert torch.allclose(joints[..., j["thorax"], :], thorax)
    assert torch.allclose(joints[..., j["spine"], :], pelvis + SPINE_FRACTION * (thorax - pelvis))
    head = mid("left_ear", "right_ear") + HEAD_TOP_FACE_RATIO * (
        mid("left_eye", "right_eye") - mid("mouth_left", "mouth_right")
    )
    assert torch.allclose(joints[..., j["head_top"], :], head)
    # Derived confidence: the minimum visibility of the sources.
    hips, shoulders = vis[..., [23, 24]].amin(-1), vis[..., [11, 12]].amin(-1)
    assert torch.equal(conf[..., j["pelvis"]], hips)
    assert torch.equal(conf[..., j["thorax"]], shoulders)
    assert torch.equal(conf[..., j["spine"]], torch.minimum(hips, shoulders))
    assert torch.equal(conf[..., j["head_top"]], vis[..., [2, 5, 7, 8, 9, 10]].amin(-1))
    with pytest.raises(ValueError):
        blazepose_to_h36m(lms[..., :17, :], vis[..., :17])


def test_blazepose_to_h36m_upright_person():
    # A frontal upright person in image pixels (y down): the head top lands above the ears.
    lms = torch.zeros(33, 2, dtype=D)
    pts = {
        0: (100, 50), 2: (108, 45), 5: (92, 45), 7: (115, 50), 8: (85, 50), 9: (105, 59), 10: (95, 59),
        11: (125, 80), 12: (75, 80), 23: (115, 180), 24: (85, 180),
    }  # fmt: skip
    for i, p in pts.items():
        lms[i] = torch.tensor(p, dtype=D)
    joints, _ = blazepose_to_h36m(lms, torch.ones(33, dtype=D))
    j = {n: i for i, n in enumerate(skeleton.JOINT_NAMES)}
    assert joints[j["head_top"]].tolist() == pytest.approx([100.0, 50 - HEAD_TOP_FACE_RATIO * 14])
    assert joints[j["spine"]].tolist() == pytest.approx([100.0, 180 - SPINE_FRACTION * 100])
    assert joints[j["pelvis"]].tolist() == pytest.approx([100.0, 180.0])


def test_detector_outputs_to_person_roi_end_to_end():
    # A person in a 480 x 640 image: hip centre at (400, 300), body-circle point at (400, 100).
    hw = (480, 640)
    roi, pad = letterbox_roi(hw, 224, dtype=D)
    m, _ = roi_affine(roi, 224)
    image_kps = torch.tensor([[400.0, 300.0], [400.0, 100.0], [400.0, 200.0], [400.0, 150.0]], dtype=D)
    input_kps = transform_points(m, image_kps) / 224  # normalised detector-input coordinates
    anchors = ssd_anchors(dtype=D)
    i = 1000
    raw_boxes = torch.zeros(1, 2254, 12, dtype=D)
    raw_boxes[0, i, 2:4] = 0.1 * 224
    raw_boxes[0, i, 4:] = ((input_kps - anchors[i, :2]) * 224).flatten()
    raw_scores = torch.full((1, 2254, 1), -10.0, dtype=D)
    raw_scores[0, i] = 3.0
    (det,) = postprocess_detections(raw_boxes, raw_scores, anchors, padding=pad)
    assert len(det) == 1
    assert close(det.keypoints[0] * torch.tensor([640.0, 480.0], dtype=D), image_kps, atol=1e-6)
    assert close(detections_to_rois(det, hw)[0], [400.0, 300.0, 500.0, 500.0, 0.0], atol=1e-5)
