"""Length units of world coordinates and camera translations.

The core keeps world coordinates in the unit of the cameras (millimetres for Human3.6M and the
paper presets); conversion to metres happens at the ROS boundary. Every conversion goes through
``MM_PER_M`` so there is exactly one factor in the code base.
"""

from __future__ import annotations

UNITS = ("mm", "m")
MM_PER_M = 1000.0


class UnitError(ValueError):
    """An unknown length unit was given."""


def check_unit(unit, argument: str = "unit") -> str:
    """Return ``unit`` if it is one of ``UNITS``, else raise ``UnitError`` naming ``argument``."""
    if not isinstance(unit, str) or unit not in UNITS:
        raise UnitError(f"{argument} must be one of {UNITS}, got {unit!r}")
    return unit


def unit_scale(from_unit: str, to_unit: str) -> float:
    """Factor that converts a length in ``from_unit`` to ``to_unit`` (multiply by it)."""
    check_unit(from_unit, "from_unit")
    check_unit(to_unit, "to_unit")
    if from_unit == to_unit:
        return 1.0
    return MM_PER_M if (from_unit, to_unit) == ("m", "mm") else 1.0 / MM_PER_M


def convert(x, from_unit: str, to_unit: str):
    """Convert ``x`` (float, numpy array or torch tensor) from ``from_unit`` to ``to_unit``.

    Same-unit conversions return ``x`` itself; mm -> m divides by ``MM_PER_M`` rather than
    multiplying by 0.001, which is not exactly representable.
    """
    check_unit(from_unit, "from_unit")
    check_unit(to_unit, "to_unit")
    if from_unit == to_unit:
        return x
    return x * MM_PER_M if to_unit == "mm" else x / MM_PER_M


def to_metres(x, unit: str):
    """Convert ``x`` (float, numpy array or torch tensor) from ``unit`` to metres."""
    return convert(x, unit, "m")


def from_metres(x, unit: str):
    """Convert ``x`` (float, numpy array or torch tensor) from metres to ``unit``."""
    return convert(x, "m", unit)
