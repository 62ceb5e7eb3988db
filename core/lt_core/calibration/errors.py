"""The error every calibration step raises for bad input (the CLI prints it, never a traceback)."""

from __future__ import annotations


class CalibrationError(ValueError):
    """Bad calibration input: no board found, unsynchronised sources, mixed image sizes, ..."""
