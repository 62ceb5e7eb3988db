"""Ray casting renderer for synthetic multi-camera images of a body made of simple volumes.

Every pixel of a (distorted) camera image is a ray of the camera model (``raygrid``): the ray
in the camera frame is ``t * (x, y, 1)`` with the pixel's undistorted normalised coordinates, so
lens distortion is the camera model's own, exactly, and the ray parameter ``t`` is the depth
along the optical axis, which is what the depth buffer holds.

Primitives (``primitives``: spheres, capsules, ellipsoids, boxes, closed cylinders) are
intersected analytically; the nearest hit wins, so self-occlusion and occluding objects are
resolved by depth. Hits are coloured by their ``Material`` and the ``Light`` (``shading``).

Speed: each primitive is intersected only inside its own pixel rectangle (the exact bounds of its
bounding spheres in the pinhole plane, mapped through the distortion), so the cost follows the
body's size on the image, not the image size.

Colours are float RGB in [0, 1] while shading; rendered views (``ViewRender.rgb``) and
``finish_image`` (``postprocess``) are uint8 **RGB** (H, W, 3). OpenCV writes BGR: convert with
``cv2.cvtColor(img, cv2.COLOR_RGB2BGR)`` before ``cv2.imwrite`` (the dataset writer does).

Rays are exact per pixel centre (no anti-aliasing): edges are hard, camera blur softens them.

The names of the modules split off this one (primitives, materials, rays, backdrops, camera
effects) stay importable from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from .backdrop import random_background
from .postprocess import NoiseField, finish_image
from .primitives import Box, Capsule, Cylinder, Ellipsoid, Sphere, ray_dot
from .raygrid import RayGrid, ray_grid
from .shading import Floor, Item, Light, Material, floor_shade, surface_shade

__all__ = [
    "Box",
    "Capsule",
    "Cylinder",
    "Ellipsoid",
    "Floor",
    "Item",
    "Light",
    "Material",
    "NoiseField",
    "RayGrid",
    "Sphere",
    "ViewRender",
    "ViewRenderer",
    "finish_image",
    "random_background",
    "ray_grid",
]

_NEAR_MM = 50.0  # primitives closer to a camera than this are not drawn in it (see ViewRenderer.render)
_RECT_SAMPLES = 9  # samples per edge of a pinhole-plane rectangle when mapping it through the distortion
_RECT_MARGIN_PX = 2  # covers the curvature of a distorted edge between samples
DEFAULT_LIGHT = Light()  # a light from above and to the side, for renderers given none


@dataclass
class ViewRender:
    """One rendered view.

    Attributes:
        rgb: (H, W, 3) uint8 RGB, before ``finish_image``.
        item_index: (H, W) int16, index of the item seen at each pixel, -1 for background/floor
            (None when rendered with ``maps=False``).
        body_mask: (H, W) bool, visible body pixels (after occlusion by objects), or None.
        box: (top, left, bottom, right) int, bottom/right exclusive (``img[top:bottom,
            left:right]``), in pixels of the undistorted (pinhole, same K) image: the box of every
            body pixel in front of the floor, occluding objects ignored (the person's extent, as
            a mask-based box would be), grown by one pixel per side so it holds the silhouette
            between the pixel samples too; clipped to the image. All zeros when no body pixel is
            in the image.
        group_boxes: (G, 4) int64, the ``box`` of each group's body items alone (other groups
            ignored too: the whole extent of each person), when rendered with ``groups``; else None.
    """

    rgb: np.ndarray
    item_index: np.ndarray
    body_mask: np.ndarray
    box: tuple
    group_boxes: np.ndarray | None = None


class ViewRenderer:
    """Renders scenes in one camera over a static backdrop and floor (set up once per sequence).

    Args:
        camera: the camera (mm world).
        background: (H, W, 3) RGB backdrop, uint8 or float in [0, 1], or None for mid grey.
        floor: a ``Floor`` drawn at world z = 0, or None.
        light: shading.
    """

    def __init__(
        self,
        camera: Camera,
        *,
        background: np.ndarray | None = None,
        floor: Floor | None = None,
        light: Light = DEFAULT_LIGHT,
    ):
        self.camera = camera
        self.rays = ray_grid(camera)
        h, w = camera.height, camera.width
        if background is None:
            background = np.full((h, w, 3), 0.5, dtype=np.float32)
        background = np.asarray(background)
        if background.shape != (h, w, 3):
            raise ValueError(f"background must have shape ({h}, {w}, 3), got {background.shape}")
        background = background.astype(np.float32) / (255.0 if background.dtype == np.uint8 else 1.0)
        self.floor = floor
        self.light = light
        self._light_cam = (camera.R @ np.asarray(light.direction)).astype(np.float32)
        # Floor plane z = 0 in the camera frame, and the world x, y of a ray's hit, as linear
        # functions of the ray (x, y, 1): world = depth * (R^T d) - R^T t.
        self._floor_normal = camera.R[:, 2]
        self._floor_offset = float(camera.R[:, 2] @ camera.t)
        self._rt_t = camera.R.T @ camera.t
        if floor is not None:
            x, y = self.rays.approximate()
            depth, wx, wy = self._floor_hit(x.reshape(-1), y.reshape(-1), world=True)
            hit = np.isfinite(depth)
            shade = floor_shade(light)
            flat = background.reshape(-1, 3)
            flat[hit] = np.clip(floor.texture(wx[hit], wy[hit]) * np.float32(shade), 0, 1)
        self.background = np.clip(np.rint(background * 255.0), 0, 255).astype(np.uint8)

    def _floor_hit(self, x: np.ndarray, y: np.ndarray, world: bool = False):
        """Depth of the rays' hits with the floor (inf where missed), and optionally world x, y."""
        if self.floor is None:
            depth = np.full(x.shape, np.inf, dtype=np.float32)
            return (depth, None, None) if world else depth
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.float32(self._floor_offset) / ray_dot(self._floor_normal, x, y)
        R = self.camera.R
        wx = depth * ray_dot(R[:, 0], x, y) - np.float32(self._rt_t[0])
        wy = depth * ray_dot(R[:, 1], x, y) - np.float32(self._rt_t[1])
        f = self.floor
        with np.errstate(invalid="ignore"):
            ok = (
                (depth > 0)
                & (np.abs(wx - np.float32(f.center_xy[0])) <= f.extent)
                & (np.abs(wy - np.float32(f.center_xy[1])) <= f.extent)
            )
        depth = np.where(ok, depth, np.float32(np.inf))
        return (depth, wx, wy) if world else depth

    def _rects(self, prims_cam: list) -> np.ndarray:
        """(N, 4) pixel rectangles (top, left, bottom, right), exclusive ends, clipped; empty = not drawn."""
        cam = self.camera
        x_lo, x_hi, y_lo, y_hi = self.rays.footprint()
        out = np.zeros((len(prims_cam), 4), dtype=np.int64)
        pinhole_rects = np.zeros((len(prims_cam), 4))
        drawn = np.zeros(len(prims_cam), dtype=bool)
        for i, prim in enumerate(prims_cam):
            centers, radii = prim.support_spheres()
            if np.any(centers[:, 2] - radii < _NEAR_MM):
                continue
            # Exact extent of a sphere's image on the pinhole plane: the tangent planes through the
            # camera's y (resp. x) axis, in the xz (resp. yz) plane.
            bounds = []
            for axis in (0, 1):
                ang = np.arctan2(centers[:, axis], centers[:, 2])
                half = np.arcsin(np.clip(radii / np.hypot(centers[:, axis], centers[:, 2]), 0, 1))
                bounds += [np.tan(ang - half).min(), np.tan(ang + half).max()]
            rect = np.array(
                [max(bounds[0], x_lo), min(bounds[1], x_hi), max(bounds[2], y_lo), min(bounds[3], y_hi)]
            )
            if rect[0] >= rect[1] or rect[2] >= rect[3]:
                continue
            pinhole_rects[i] = rect
            drawn[i] = True
        if not drawn.any():
            return out
        # The rectangle's border, mapped through the distortion, bounds its image (the map is
        # one-to-one over the image), so its samples give the pixel rectangle.
        s = np.linspace(0.0, 1.0, _RECT_SAMPLES)
        r = pinhole_rects[drawn]
        xs = r[:, 0:1] + (r[:, 1:2] - r[:, 0:1]) * s
        ys = r[:, 2:3] + (r[:, 3:4] - r[:, 2:3]) * s
        ones = np.ones_like(s)
        border_x = np.concatenate([xs, xs, r[:, 0:1] * ones, r[:, 1:2] * ones], axis=1)
        border_y = np.concatenate([r[:, 2:3] * ones, r[:, 3:4] * ones, ys, ys], axis=1)
        K = cam.K
        pin = np.stack(
            [K[0, 0] * border_x + K[0, 1] * border_y + K[0, 2], K[1, 1] * border_y + K[1, 2]], axis=-1
        )
        uv = cam.distort_points(pin)
        lo = np.floor(np.nanmin(uv, axis=1)).astype(np.int64) - _RECT_MARGIN_PX
        hi = np.ceil(np.nanmax(uv, axis=1)).astype(np.int64) + _RECT_MARGIN_PX + 1
        rect = np.stack([lo[:, 1], lo[:, 0], hi[:, 1], hi[:, 0]], axis=1)
        rect = np.clip(rect, 0, [cam.height, cam.width, cam.height, cam.width])
        empty = (rect[:, 2] <= rect[:, 0]) | (rect[:, 3] <= rect[:, 1])
        rect[empty] = 0
        out[drawn] = rect
        return out

    def render(self, items, *, maps: bool = True, groups=None) -> ViewRender:
        """Render ``items`` (a sequence of ``Item``) over the backdrop and floor.

        ``maps=False`` skips the full-size ``item_index`` and ``body_mask`` (None then), which
        a dataset writer does not need. Primitives that come within 50 mm of the camera plane
        are not drawn in this view (a generator keeps objects away from the cameras; the person
        never comes that close).

        ``groups``: (N,) ints, the person (0..G-1) each item belongs to, -1 for none; the view's
        ``group_boxes`` then hold each person's own box. The image does not depend on it.
        """
        cam = self.camera
        h, w = cam.height, cam.width
        items = list(items)
        group_of, extents = _group_extents(groups, len(items))
        prims = [it.primitive.in_camera(cam.R, cam.t) for it in items]
        rects = self._rects(prims)
        rgb = self.background.copy()
        index = np.full((h, w), -1, dtype=np.int16) if maps else None
        body_mask = np.zeros((h, w), dtype=bool) if maps else None
        valid = (rects[:, 2] > rects[:, 0]) & (rects[:, 3] > rects[:, 1])
        if not valid.any():
            return ViewRender(rgb, index, body_mask, (0, 0, 0, 0), _group_boxes(extents, h, w))
        # Buffers over the union of the rectangles; rays and floor depth per rectangle, so the
        # rays of the empty space between a person and a distant object are never computed.
        top, left = rects[valid, 0].min(), rects[valid, 1].min()
        bottom, right = rects[valid, 2].max(), rects[valid, 3].max()
        depth = np.full((bottom - top, right - left), np.inf, dtype=np.float32)
        idx = np.full(depth.shape, -1, dtype=np.int16)
        col = rgb[top:bottom, left:right]  # a view: writes go to rgb
        body_cover = np.zeros(depth.shape, dtype=bool)
        body_u, body_v = [], []
        light = self.light
        K = cam.K
        for i in np.flatnonzero(valid):
            x, y = self.rays.get(*rects[i])
            r0, c0, r1, c1 = rects[i] - [top, left, top, left]
            t = prims[i].hit(x, y)
            floor_t = self._floor_hit(x, y)
            front = t < floor_t
            if items[i].is_body and group_of is not None and group_of[i] >= 0 and front.any():
                fy, fx = y[front], x[front]
                _extend(extents[group_of[i]], K[0, 0] * fx + K[0, 1] * fy + K[0, 2], K[1, 1] * fy + K[1, 2])
            if items[i].is_body:
                cover = front & ~body_cover[r0:r1, c0:c1]
                if cover.any():
                    body_cover[r0:r1, c0:c1] |= cover
                    body_u.append(K[0, 0] * x[cover] + K[0, 1] * y[cover] + K[0, 2])
                    body_v.append(K[1, 1] * y[cover] + K[1, 2])
            win = front & (t < depth[r0:r1, c0:c1])
            if not win.any():
                continue
            rr, cc = np.nonzero(win)
            xs, ys, ts = x[rr, cc], y[rr, cc], t[rr, cc]
            normal, local = prims[i].surface(xs, ys, ts)
            view = -np.stack([xs, ys, np.ones_like(xs)], axis=-1)
            view /= np.linalg.norm(view, axis=-1, keepdims=True)
            shade = surface_shade(light, normal, self._light_cam, view)
            colour = items[i].material.albedo(prims[i], local) * shade[:, None]
            depth[r0 + rr, c0 + cc] = ts
            col[r0 + rr, c0 + cc] = np.clip(np.rint(colour * 255.0), 0, 255).astype(np.uint8)
            idx[r0 + rr, c0 + cc] = i
        if maps:
            is_body = np.array([it.is_body for it in items])
            index[top:bottom, left:right] = idx
            body_mask[top:bottom, left:right] = (idx >= 0) & is_body[np.maximum(idx, 0)]
        box = (0, 0, 0, 0)
        if body_u:
            u, v = np.concatenate(body_u), np.concatenate(body_v)
            box = _pixel_box(u.min(), u.max(), v.min(), v.max(), h, w)
        return ViewRender(rgb, index, body_mask, box, _group_boxes(extents, h, w))


def _pixel_box(u_min, u_max, v_min, v_max, h: int, w: int) -> tuple:
    """(top, left, bottom, right) whole-pixel box of body pixel centres spanning these extremes.

    The silhouette reaches up to a pixel spacing past the outermost body pixel centres (the next
    centre is not on the body): the box keeps that pixel, so it contains the body itself and not
    only its samples. Pixel i covers [i - 0.5, i + 0.5]. All zeros when nothing is in the image.
    """
    b_top, b_left = max(int(np.floor(v_min - 0.5)), 0), max(int(np.floor(u_min - 0.5)), 0)
    b_bottom, b_right = min(int(np.ceil(v_max + 1.5)), h), min(int(np.ceil(u_max + 1.5)), w)
    if b_bottom > b_top and b_right > b_left:
        return (b_top, b_left, b_bottom, b_right)
    return (0, 0, 0, 0)


def _group_extents(groups, count: int):
    """(per-item group array, per-group [u_min, u_max, v_min, v_max]) of a ``groups`` argument,
    or (None, None) without one."""
    if groups is None:
        return None, None
    group_of = np.asarray(groups, dtype=np.int64).reshape(-1)
    if len(group_of) != count:
        raise ValueError(f"groups must give one group per item ({count}), got {len(group_of)}")
    if (group_of < -1).any():
        raise ValueError("groups must be person indices >= 0, or -1 for items of no person")
    size = int(group_of.max()) + 1 if count else 0
    return group_of, [[np.inf, -np.inf, np.inf, -np.inf] for _ in range(size)]


def _extend(extent: list, u: np.ndarray, v: np.ndarray) -> None:
    """Grow a group's [u_min, u_max, v_min, v_max] by body pixel centres (u, v)."""
    extent[0], extent[1] = min(extent[0], float(u.min())), max(extent[1], float(u.max()))
    extent[2], extent[3] = min(extent[2], float(v.min())), max(extent[3], float(v.max()))


def _group_boxes(extents, h: int, w: int) -> np.ndarray | None:
    """(G, 4) int64 boxes of the groups' extents (zeros for a group with no body pixel)."""
    if extents is None:
        return None
    out = np.zeros((len(extents), 4), dtype=np.int64)
    for g, (u_min, u_max, v_min, v_max) in enumerate(extents):
        if u_min <= u_max:
            out[g] = _pixel_box(u_min, u_max, v_min, v_max, h, w)
    return out
