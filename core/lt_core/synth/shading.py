"""What the renderer paints on a hit: materials of the volumes, the light, and the floor's texture.

Colours are float RGB in [0, 1]. Shading is Lambert + ambient for one directional light plus a
weak fill light at the camera (see ``Light``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MATERIAL_PATTERNS", "Floor", "Item", "Light", "Material", "floor_shade", "surface_shade"]


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0:
        raise ValueError(f"direction must be a finite non-zero vector, got {v.tolist()}")
    return v / n


MATERIAL_PATTERNS = ("solid", "bands", "hair", "checker")


@dataclass(frozen=True)
class Material:
    """Surface colour of a primitive, as a function of its local coordinates (same in every view).

    Patterns: ``"solid"`` (``colour``); ``"bands"``: stripes across local axis 2 (the capsule axis,
    an ellipsoid's third axis), ``colour2`` on a ``duty`` share of each ``period`` mm;
    ``"hair"``: for head ellipsoids (axes lateral, forward, up), ``colour2`` on the back and top
    of the head and ``colour`` (skin) on the face, so a view tells front from back;
    ``"checker"``: 3D checker of ``period`` mm cells in ``colour`` / ``colour2``.
    """

    colour: tuple
    colour2: tuple | None = None
    pattern: str = "solid"
    period: float = 60.0
    duty: float = 0.5

    def __post_init__(self):
        c = np.clip(np.asarray(self.colour, dtype=np.float64).reshape(3), 0, 1)
        object.__setattr__(self, "colour", tuple(c.tolist()))
        c2 = (
            c
            if self.colour2 is None
            else np.clip(np.asarray(self.colour2, dtype=np.float64).reshape(3), 0, 1)
        )
        object.__setattr__(self, "colour2", tuple(c2.tolist()))
        if self.pattern not in MATERIAL_PATTERNS:
            raise ValueError(f"pattern must be one of {MATERIAL_PATTERNS}, got {self.pattern!r}")
        if not self.period > 0 or not 0 <= self.duty <= 1:
            raise ValueError(f"period must be > 0 and duty in [0, 1], got {self.period}, {self.duty}")

    def albedo(self, primitive, local: np.ndarray) -> np.ndarray:
        """(N, 3) colours at (N, 3) local coordinates of ``primitive``."""
        c1 = np.asarray(self.colour, dtype=np.float32)
        c2 = np.asarray(self.colour2, dtype=np.float32)
        if self.pattern == "solid":
            return np.broadcast_to(c1, local.shape)
        if self.pattern == "bands":
            second = np.mod(local[:, 2], np.float32(self.period)) < np.float32(self.duty * self.period)
        elif self.pattern == "hair":
            semi = getattr(primitive, "semi_axes", np.ones(3)).astype(np.float32)
            u = local / semi
            # Face: the front of the head below the hairline; hair everywhere else.
            second = (u[:, 1] < 0.25) | (u[:, 2] > 0.45 + 0.25 * u[:, 1])
        else:
            cells = np.floor(local / np.float32(self.period)).astype(np.int64).sum(axis=-1)
            second = (cells & 1).astype(bool)
        return np.where(second[:, None], c2, c1)


@dataclass(frozen=True)
class Item:
    """A primitive with its material; ``is_body`` marks the person (for masks and boxes)."""

    primitive: object
    material: Material
    is_body: bool = True
    name: str = ""


@dataclass(frozen=True)
class Light:
    """Lambert + ambient shading. ``direction``: world unit vector towards the light.

    ``fill`` is a weak light at the camera (its share of n . view), which keeps the sides facing
    away from the main light from being flat.
    """

    direction: tuple = (0.3, -0.4, 0.87)
    ambient: float = 0.35
    diffuse: float = 0.65
    fill: float = 0.15

    def __post_init__(self):
        object.__setattr__(self, "direction", tuple(_unit(self.direction).tolist()))


FLOOR_GRAIN_CELL_MM = 25.0  # side of a cell of the floor's grain texture
FLOOR_GRAIN_CELLS = 64  # the grain repeats every this many cells


@dataclass(frozen=True)
class Floor:
    """A floor plane at world z = 0: a checker of ``tile`` mm in two colours, plus a noise texture.

    Drawn within ``extent`` mm (a square half side) of ``center_xy``; beyond it the backdrop shows.
    """

    colour: tuple = (0.55, 0.5, 0.45)
    colour2: tuple = (0.4, 0.37, 0.33)
    tile: float = 500.0
    texture_amplitude: float = 0.06
    extent: float = 6000.0
    center_xy: tuple = (0.0, 0.0)
    texture_seed: int = 0

    def texture(self, xw: np.ndarray, yw: np.ndarray) -> np.ndarray:
        """(N, 3) albedo at world floor points."""
        cell = np.floor(xw / self.tile).astype(np.int64) + np.floor(yw / self.tile).astype(np.int64)
        second = (cell & 1).astype(bool)
        col = np.where(
            second[:, None], np.asarray(self.colour2, np.float32), np.asarray(self.colour, np.float32)
        )
        # A fixed random texture of small cells wrapped over a square of them, as grain on the tiles.
        n = FLOOR_GRAIN_CELLS
        grain = np.random.default_rng(self.texture_seed).uniform(-1, 1, (n, n)).astype(np.float32)
        gi = np.mod(np.floor(xw / FLOOR_GRAIN_CELL_MM).astype(np.int64), n)
        gj = np.mod(np.floor(yw / FLOOR_GRAIN_CELL_MM).astype(np.int64), n)
        return col * (1 + np.float32(self.texture_amplitude) * grain[gi, gj])[:, None]


def surface_shade(light: Light, normal: np.ndarray, to_light: np.ndarray, to_eye: np.ndarray) -> np.ndarray:
    """(N,) brightness factors of surface points: ambient + diffuse (n . l) + fill (n . v), float32.

    Args:
        normal: (N, 3) unit surface normals; ``to_light``: (3,) float32 unit vector towards the
            light and ``to_eye``: (N, 3) unit vectors towards the camera, all in one frame.
    """
    return (
        np.float32(light.ambient)
        + np.float32(light.diffuse) * np.maximum(normal @ to_light, 0)
        + np.float32(light.fill) * np.maximum(np.sum(normal * to_eye, axis=-1), 0)
    )


def floor_shade(light: Light) -> float:
    """Brightness of the floor (normal +z): ambient + diffuse, one value for the whole plane (the
    floor is painted into a view's backdrop once, without the fill term)."""
    return light.ambient + light.diffuse * max(0.0, float(light.direction[2]))
