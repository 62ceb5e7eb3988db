"""Learning curves from ``lt-train`` logs: training MPJPE (smoothed) and validation MPJPE per step.

    python -m lt_core.training.curves --out curves.png runs/live_alg/train_log.jsonl ...

Several logs share one figure, one colour per run: a staged recipe (a backbone, then the models
started from it) reads as one story.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def read_log(path) -> dict:
    """{"train": [(step, loss, mpjpe_mm)], "val": [(step, mpjpe_mm)]} of one ``train_log.jsonl``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"training log {path} does not exist")
    train, val = [], []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}:{number}: not a JSON line ({exc})") from None
        if "loss" in record:
            train.append((record["step"], record["loss"], record.get("train_mpjpe_mm", float("nan"))))
        for key in ("val", "final_val"):
            if key in record and record[key].get("mpjpe_mm") is not None:
                val.append((record["step"], record[key]["mpjpe_mm"]))
    return {"train": train, "val": val}


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Running median (robust to the DLT's occasional wild batches early in training)."""
    if len(values) < window:
        return values
    pad = np.pad(values, (window // 2, window - 1 - window // 2), mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(pad, window), axis=-1)


def plot_learning_curves(logs: dict, out, *, title: str = "", window: int = 9) -> Path:
    """``logs``: {run name: train_log.jsonl path}; writes a PNG with train (thin) and validation
    (markers) MPJPE against the step, log-scaled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not logs:
        raise ValueError("plot_learning_curves needs at least one log")
    fig, ax = plt.subplots(figsize=(8, 4.8))
    for k, (name, path) in enumerate(logs.items()):
        log = read_log(path)
        color = f"C{k}"
        if log["train"]:
            steps, _, err = (np.array(v, dtype=float) for v in zip(*log["train"]))
            ax.plot(
                steps,
                _smooth(err, window),
                color=color,
                lw=1,
                alpha=0.7,
                label=f"{name}: train (running median)",
            )
        if log["val"]:
            steps, err = (np.array(v, dtype=float) for v in zip(*log["val"]))
            ax.plot(steps, err, "o-", color=color, lw=2, label=f"{name}: held-out motion")
    ax.set_yscale("log")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("MPJPE (mm)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def _run_name(path) -> str:
    """runs/<name>/train_log.jsonl or <name>.train_log.jsonl -> <name>."""
    path = Path(path)
    return (
        path.parent.name
        if path.name == "train_log.jsonl"
        else path.name.removesuffix(".jsonl").removesuffix(".train_log")
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lt_core.training.curves", description=__doc__.split("\n")[0]
    )
    parser.add_argument("logs", nargs="+", help="train_log.jsonl files (the run name is the parent folder's)")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--title", default="")
    args = parser.parse_args(argv)
    try:
        path = plot_learning_curves({_run_name(p): p for p in args.logs}, args.out, title=args.title)
    except (OSError, ValueError) as exc:
        parser.exit(2, f"error: {exc}\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
