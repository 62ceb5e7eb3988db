"""Loading and saving model weights, including the published checkpoints as they are.

``load_weights`` is the one loading entry point. It accepts a file path or an in-memory state dict
and copes with what the released files and common training setups produce:

- ``{"state_dict": ...}`` or ``{"model": ...}`` wrappers (ours, and many training scripts');
- ``module.`` key prefixes (saved under ``DataParallel`` / ``DistributedDataParallel``);
- files saved on a GPU, loaded on a CPU-only machine (``map_location``);
- half-precision storage (cast to the dtype of the model's own tensors);
- the backbone-only release ``pose_resnet_4.5_pixels_human36m.pth``: keys without the
  ``backbone.`` prefix (``conv1``, ``layer1``..``layer4``, ``deconv_layers``, ``final_layer``). It
  is recognised by its keys, loaded into ``model.backbone`` only (confidence heads, the volumetric
  1x1 conv and V2V keep their initialisation), and when its ``final_layer`` has more output channels
  than the model has joints (it was trained with a larger joint set) the first J filters are used.

A file that does not fit the model raises :class:`WeightsMismatchError` naming the file and some of
the missing, unexpected and mismatched keys.
"""

from __future__ import annotations

import logging
import os
import pickle
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

__all__ = [
    "load_weights",
    "save_weights",
    "read_checkpoint",
    "WeightsMismatchError",
    "BACKBONE_PREFIX",
    "default_weights_path",
    "export_weights",
    "DEFAULT_WEIGHTS_DIR",
]

log = logging.getLogger(__name__)

BACKBONE_PREFIX = "backbone."
_WRAPPER_KEYS = ("state_dict", "model")
_BACKBONE_TOP_LEVEL = (
    "conv1.",
    "bn1.",
    "layer1.",
    "layer2.",
    "layer3.",
    "layer4.",
    "deconv_layers.",
    "final_layer.",
)
_SHOW = 5  # keys listed per category in error messages

PathOrStateDict = str | os.PathLike | Mapping[str, Any]


class WeightsMismatchError(ValueError):
    """The weights do not fit the model: missing, unexpected or differently shaped tensors."""

    def __init__(self, source: str, missing=(), unexpected=(), mismatched=(), note: str = ""):
        self.source = source
        self.missing = list(missing)
        self.unexpected = list(unexpected)
        self.mismatched = list(mismatched)  # (key, file shape, model shape)
        parts = []
        if self.missing:
            parts.append(f"{len(self.missing)} missing key(s) (e.g. {', '.join(self.missing[:_SHOW])})")
        if self.unexpected:
            parts.append(
                f"{len(self.unexpected)} unexpected key(s) (e.g. {', '.join(self.unexpected[:_SHOW])})"
            )
        if self.mismatched:
            shown = ", ".join(
                f"{k}: file {tuple(a)} vs model {tuple(b)}" for k, a, b in self.mismatched[:_SHOW]
            )
            parts.append(f"{len(self.mismatched)} shape mismatch(es) (e.g. {shown})")
        message = f"weights {source} do not match the model: " + "; ".join(parts)
        if note:
            message += f". {note}"
        super().__init__(message)


def _model_label(model: nn.Module) -> str:
    config = getattr(model, "config", None)
    return f"preset {config.name!r}" if config is not None else type(model).__name__


def read_checkpoint(
    source: PathOrStateDict, map_location="cpu"
) -> tuple[dict[str, Tensor], dict[str, Any], str]:
    """(state dict with wrappers and ``module.`` prefixes removed, metadata, source label)."""
    meta: dict[str, Any] = {}
    if isinstance(source, Mapping):
        label, data = "<state dict>", source
    else:
        path = Path(source)
        label = f"file '{path}'"
        if not path.is_file():
            raise FileNotFoundError(
                f"weights file not found: '{path}'" + (" (it is a directory)" if path.is_dir() else "")
            )
        try:
            # weights_only: a checkpoint is data; refusing arbitrary pickled objects keeps loading a
            # downloaded file from running code.
            data = torch.load(path, map_location=map_location, weights_only=True)
        except pickle.UnpicklingError as e:
            if "weights only" in str(e).lower() or "weights_only" in str(e):
                raise ValueError(
                    f"weights {label} holds Python objects other than tensors and plain containers, so "
                    f"it is not loaded automatically; if you trust it, pass "
                    f"torch.load(path, weights_only=False) (or its state-dict entry) to load_weights "
                    f"instead. torch said: {e}"
                ) from e
            raise ValueError(f"weights {label} is not a PyTorch checkpoint: {e}") from e
        except (RuntimeError, EOFError) as e:
            raise ValueError(f"weights {label} is not a readable PyTorch checkpoint: {e}") from e
    # Unwrap {"state_dict": {...}, "meta": {...}} / {"model": {...}}, possibly nested.
    while isinstance(data, Mapping):
        inner = next((k for k in _WRAPPER_KEYS if isinstance(data.get(k), Mapping)), None)
        if inner is None:
            break
        if isinstance(data.get("meta"), Mapping):
            meta = dict(data["meta"])
        data = data[inner]
    if not isinstance(data, Mapping) or not data:
        raise ValueError(f"weights {label} hold no state dict (got {type(data).__name__})")
    state = {}
    for key, value in data.items():
        if not isinstance(key, str) or not isinstance(value, Tensor):
            raise ValueError(f"weights {label}: entry {key!r} is a {type(value).__name__}, not a tensor")
        while key.startswith("module."):
            key = key[len("module.") :]
        state[key] = value
    return state, meta, label


def _is_backbone_only(state: Mapping[str, Tensor], model: nn.Module) -> bool:
    """The published backbone file: backbone keys at the top level, and a model with a backbone."""
    if not isinstance(getattr(model, "backbone", None), nn.Module):
        return False
    return all(k.startswith(_BACKBONE_TOP_LEVEL) for k in state) and any(
        k.startswith("final_layer.") for k in state
    )


def _compare(state: Mapping[str, Tensor], target: Mapping[str, Tensor]):
    missing = [k for k in target if k not in state]
    unexpected = [k for k in state if k not in target]
    mismatched = [
        (k, state[k].shape, target[k].shape)
        for k in state
        if k in target and state[k].shape != target[k].shape
    ]
    return missing, unexpected, mismatched


def _cast_like(state: Mapping[str, Tensor], target: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """Floating tensors to the dtype of the model's own (fp16 files into fp32 models, and back)."""
    out = {}
    for k, v in state.items():
        t = target.get(k)
        if t is not None and v.is_floating_point() and t.is_floating_point() and v.dtype != t.dtype:
            v = v.to(t.dtype)
        out[k] = v
    return out


def load_weights(
    model: nn.Module, source: PathOrStateDict, *, strict: bool = True, map_location="cpu"
) -> nn.Module:
    """Load ``source`` (a path or a state dict) into ``model`` in place and return ``model``.

    Args:
        model: a net from ``build_model`` (or any module; the backbone-only case needs a
            ``backbone`` attribute).
        source: file path or state dict, in any of the layouts the module docstring lists.
        strict: require every key of the model (of its backbone's trunk, upsampling and heatmap
            layers for the backbone-only file) and no others. With ``strict=False`` missing and
            unexpected keys are tolerated; shape mismatches never are.
        map_location: passed to ``torch.load`` (default "cpu", so GPU-saved files load anywhere).

    Raises:
        FileNotFoundError: the path does not exist.
        WeightsMismatchError: keys or shapes do not fit.
        ValueError: the file is not a state dict.
    """
    state, meta, label = read_checkpoint(source, map_location=map_location)
    if _is_backbone_only(state, model):
        _load_backbone_only(model, state, label, strict)
        return model

    target = model.state_dict()
    if (
        not any(k.startswith(BACKBONE_PREFIX) for k in target)
        and any(k.startswith(BACKBONE_PREFIX) for k in state)
        and not any(k in target for k in state)
    ):
        # A bare backbone module given a whole-net file: take the file's backbone part.
        state = {k[len(BACKBONE_PREFIX) :]: v for k, v in state.items() if k.startswith(BACKBONE_PREFIX)}
    missing, unexpected, mismatched = _compare(state, target)
    if mismatched or (strict and (missing or unexpected)):
        note = ""
        config = getattr(model, "config", None)
        if meta.get("preset") and (config is None or meta["preset"] != config.name):
            note = f"The file was saved from preset {meta['preset']!r}"
        elif any(k.startswith(BACKBONE_PREFIX) for k in target) and not any(
            k.startswith(BACKBONE_PREFIX) for k in state
        ):
            note = "The file's keys have no 'backbone.' prefix but are not a backbone-only file either"
        raise WeightsMismatchError(
            f"{label} for {_model_label(model)}", missing, unexpected, mismatched, note
        )
    model.load_state_dict(_cast_like(state, target), strict=strict)
    return model


def _load_backbone_only(model: nn.Module, state: dict[str, Tensor], label: str, strict: bool) -> None:
    backbone = model.backbone
    target = backbone.state_dict()
    num_joints = target["final_layer.weight"].shape[0]
    state = dict(state)
    extra = state["final_layer.weight"].shape[0] - num_joints if "final_layer.weight" in state else 0
    if extra > 0:
        # Trained with a larger joint set: its first J heatmap filters are the Human3.6M joints
        # the published models start from.
        state["final_layer.weight"] = state["final_layer.weight"][:num_joints]
        if "final_layer.bias" in state:
            state["final_layer.bias"] = state["final_layer.bias"][:num_joints]
    # The heads are not in that file; they keep their initialisation by design.
    required = {k: v for k, v in target.items() if not k.startswith(("alg_confidences.", "vol_confidences."))}
    missing, unexpected, mismatched = _compare(state, required)
    unexpected = [k for k in unexpected if k not in target]
    if mismatched or (strict and (missing or unexpected)):
        raise WeightsMismatchError(
            f"{label} (backbone-only) for the backbone of {_model_label(model)}",
            missing,
            unexpected,
            mismatched,
        )
    backbone.load_state_dict(_cast_like(state, target), strict=False)
    log.info(
        "loaded backbone-only weights from %s into %s%s; other parts keep their initialisation",
        label,
        _model_label(model),
        f" (first {num_joints} of {num_joints + extra} heatmap filters)" if extra > 0 else "",
    )


def save_weights(
    model: nn.Module,
    path: str | os.PathLike,
    *,
    half: bool = False,
    metadata: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write ``{"state_dict": ..., "meta": {...}}`` to ``path`` (loadable by :func:`load_weights`).

    Args:
        half: store floating tensors as float16 (half the size; loading casts them back).
        metadata: extra plain-data entries for ``meta`` (str, numbers, bool, None, lists, tuples,
            dicts of those), so the file stays loadable with ``weights_only=True``.
        overwrite: replace an existing file (refused otherwise).

    ``meta`` always holds ``format``, ``preset`` and ``config`` (when the model has a config) and
    ``half``. The file is written to a temporary name and renamed, so an interrupted save never
    leaves a truncated checkpoint under ``path``.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"weights file '{path}' exists; pass overwrite=True to replace it")
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    if half:
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    config = getattr(model, "config", None)
    meta: dict[str, Any] = {"format": "lt_core.weights/1", "half": bool(half)}
    if config is not None:
        meta["preset"] = config.name
        meta["config"] = config.to_dict()
    if metadata:
        meta.update(metadata)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save({"state_dict": state, "meta": meta}, tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files; weights are for sharing
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


# The default weights shipped with the package (trained by tools/train_default_weights.sh).
DEFAULT_WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "data" / "weights"


def default_weights_path(preset: str) -> Path:
    """Path of the shipped weights of ``preset``; FileNotFoundError (listing what ships) if none."""
    path = DEFAULT_WEIGHTS_DIR / f"{preset}.pth"
    if not path.is_file():
        shipped = sorted(p.stem for p in DEFAULT_WEIGHTS_DIR.glob("*.pth"))
        raise FileNotFoundError(
            f"no shipped weights for preset {preset!r} (shipped: {shipped}); "
            f"pass a weights file trained with lt-train"
        )
    return path


# The one vocabulary of weights, everywhere (PipelineConfig.weights, the node's weights parameter,
# the CLIs): the preset's shipped weights, a random initialisation, or a file.
WEIGHTS_SHIPPED = "shipped"
WEIGHTS_RANDOM = "random"


def resolve_weights(preset: str | None, value: str) -> str | None:
    """The weights file to load into ``preset``'s model for ``value``, or None for none (preset
    None: the value alone is checked, e.g. for a preset found unknown already).

    ``"shipped"``: the file lt_core ships for the preset; None where it ships none (a random
    initialisation) or where the preset is built with its trained weights (BlazePose's).
    ``"random"``: None (a seeded random initialisation: tests and timing only; presets built with
    their weights keep them). Anything else: a weights file, which must exist.

    Raises:
        FileNotFoundError: no such file.
        ValueError: an unknown preset, an empty value, or a file for a preset built with its weights.
    """
    from .presets import get_config

    builtin = preset is not None and get_config(preset).builtin_weights
    if value == WEIGHTS_RANDOM:
        return None
    if value == WEIGHTS_SHIPPED:
        path = DEFAULT_WEIGHTS_DIR / f"{preset}.pth"
        return None if preset is None or builtin or not path.is_file() else str(path)
    if not isinstance(value, str) or not value:
        raise ValueError(
            f"weights must be {WEIGHTS_SHIPPED!r}, {WEIGHTS_RANDOM!r} or a weights file, got {value!r}"
        )
    if builtin:
        raise ValueError(
            f"preset {preset!r} comes with its trained weights (BlazePose's): weights must be "
            f"{WEIGHTS_SHIPPED!r}, got {value!r}"
        )
    if not Path(value).is_file():
        raise FileNotFoundError(
            f"weights file not found: {value!r} ({WEIGHTS_SHIPPED!r} for the preset's shipped weights, "
            f"{WEIGHTS_RANDOM!r} for a random initialisation)"
        )
    return value


def export_weights(source, destination, *, half: bool = True, overwrite: bool = False) -> Path:
    """Re-save a training run's weights (or a checkpoint) for shipping: the preset's model is
    rebuilt from the file's metadata and loaded strictly, so a file that does not fit is refused."""
    from .presets import build_model

    state, meta, label = read_checkpoint(source)
    preset = meta.get("preset")
    if not preset:
        raise ValueError(f"{label} records no preset: cannot rebuild its model")
    model = load_weights(build_model(preset, **(meta.get("overrides") or {})), state, strict=True)
    extra = {k: v for k, v in meta.items() if k not in ("format", "half", "preset", "config")}
    return save_weights(model, destination, half=half, metadata=extra, overwrite=overwrite)


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m lt_core.models.weights",
        description="Re-save weights for shipping (strict load, optional fp16).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    export = sub.add_parser("export", help="SRC -> DST, loaded strictly into the preset recorded in SRC")
    export.add_argument("source")
    export.add_argument("destination")
    export.add_argument("--half", action="store_true", help="store float tensors as float16")
    export.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    try:
        path = export_weights(args.source, args.destination, half=args.half, overwrite=args.overwrite)
    except (OSError, ValueError) as exc:
        parser.exit(2, f"error: {exc}\n")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
