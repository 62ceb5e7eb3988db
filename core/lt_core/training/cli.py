"""``lt-train --config config/models/<preset>.yaml``: train a model (see lt_core.training.trainer).

Multi-GPU / multi-process: ``torchrun --nproc_per_node N -m lt_core.training.cli --config ...``.
"""

from __future__ import annotations

import argparse
import json
import os

import torch

from .config import TrainConfig
from .trainer import train


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True, help="training YAML")
    parser.add_argument("--out-dir", help="override out_dir")
    parser.add_argument("--max-steps", type=int, help="override max_steps")
    parser.add_argument("--device", help="override device (cpu, cuda, auto)")
    parser.add_argument("--no-resume", action="store_true", help="refuse to continue an existing run")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    cfg = TrainConfig.from_yaml(args.config)
    if args.out_dir:
        cfg.out_dir = args.out_dir
    if args.max_steps:
        cfg.max_steps = args.max_steps
    if args.device:
        cfg.device = args.device
    summary = train(cfg, resume=not args.no_resume, progress=not args.no_progress)
    if int(os.environ.get("RANK", "0")) == 0:  # under torchrun every rank gets the same summary
        print(json.dumps(summary, indent=2))
    if torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
