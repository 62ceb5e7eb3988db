"""Train :class:`lt_core.models.heatmap_volumetric.HeatmapVolumetricNet` on simulated evidence.

    python -m lt_core.training.evidence_train --out runs/heatmap_vol --steps N

Data: ``lt_core.synth.evidence.EvidenceSimulator`` on the training capture 01_01 (Human3.6M and
random 2-8 camera rigs, mirroring, limb perturbation, the measured BlazePose error model); the
validation set is a fixed draw of the held-out capture 01_03 (never trained on), on which the DLT of
the same simulated 2D joints (confidence weighted) is reported beside the model.

Loss: the paper's volumetric loss (``losses.volumetric_loss``: L1 + 0.01 x cross-entropy of the
softmaxed volume at the voxel of each true joint), cube turned about the vertical axis at random
(the paper's only augmentation). Adam, cosine schedule with a linear warm-up.

Every batch is drawn from the seed (``--seed``, step), so resuming from a checkpoint
(``<out>/checkpoint.pth``: model, optimiser, schedule, step) replays exactly the run that was
interrupted. Log: ``<out>/log.jsonl``, one JSON object per logged step / validation.
At the end the weights are written fp16 to ``<out>/weights.pth`` (and ``--export``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import torch

from .. import skeleton
from ..geometry import triangulate_dlt
from ..geometry.volume import refine_in_joint_cubes, volume_values_at
from ..losses import volumetric_loss
from ..models.heatmap_volumetric import HeatmapVolumetricConfig, HeatmapVolumetricNet, save_heatmap_volumetric
from ..synth.evidence import EvidenceBatch, EvidenceSimulator

__all__ = ["dlt_of_batch", "evaluate_batches", "fine_of_batch", "main", "train", "train_step"]


def dlt_of_batch(batch: EvidenceBatch) -> torch.Tensor:
    """(B, J, 3) confidence-weighted DLT of the simulated 2D joints (heatmap pixels)."""
    mask = batch.view_mask[:, None].expand(-1, skeleton.NUM_JOINTS, -1)
    return triangulate_dlt(
        batch.keypoints.permute(0, 2, 1, 3), batch.proj[:, None], batch.confidences.permute(0, 2, 1), mask
    ).points


def fine_of_batch(points: torch.Tensor, batch: EvidenceBatch, side: float = 400.0) -> torch.Tensor:
    """(B, J, 3) the fine stage of ``BlazePoseVolumetricNet`` on the model's joints ``points``: each
    joint read in its own cube from the simulated 2D joints (heatmap pixels, so 1 px of spread,
    the 4 crop px the net uses), views below the net's 0.2 confidence left out."""
    usable = batch.view_mask[:, :, None] & (batch.confidences >= 0.2)
    weights = torch.where(usable, batch.confidences, torch.zeros_like(batch.confidences))
    return refine_in_joint_cubes(
        points, batch.keypoints, batch.proj, weights, side_length=side, sigma_px=1.0
    ).points


def train_step(model, optimizer, batch: EvidenceBatch, rotation: torch.Tensor, beta: float = 0.01) -> dict:
    """One optimiser step on a batch; returns the loss terms."""
    model.train()
    out = model(
        batch.evidence,
        batch.proj,
        pelvis=batch.pelvis,
        view_mask=batch.view_mask,
        confidences=batch.confidences,
        cube_rotation=rotation,
    )
    p_gt = volume_values_at(out.volumes, out.cube_coords, batch.joints)
    loss = volumetric_loss(out.keypoints_3d, batch.joints, out.valid, p_gt, beta=beta)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    mpjpe = (out.keypoints_3d - batch.joints).norm(dim=-1).nanmean()
    return {"loss": float(loss.detach()), "mpjpe": float(mpjpe.detach())}


@torch.inference_mode()
def evaluate_batches(model, batches) -> dict:
    """MPJPE (mm) of the model, of the model + the fine stage and of the DLT over fixed batches."""
    model.eval()
    vol, fine, dlt = [], [], []
    for b in batches:
        out = model(b.evidence, b.proj, pelvis=b.pelvis, view_mask=b.view_mask, confidences=b.confidences)
        vol.append((out.keypoints_3d - b.joints).norm(dim=-1))
        fine.append((fine_of_batch(out.keypoints_3d, b) - b.joints).norm(dim=-1))
        dlt.append((dlt_of_batch(b) - b.joints).norm(dim=-1))
    vol, fine, dlt = torch.cat(vol), torch.cat(fine), torch.cat(dlt)
    return {
        "val_mpjpe": float(vol.nanmean()),
        "val_median": float(vol.nanmedian()),
        "val_fine_mpjpe": float(fine.nanmean()),
        "val_fine_median": float(fine.nanmedian()),
        "val_dlt_mpjpe": float(dlt.nanmean()),
        "val_dlt_median": float(dlt.nanmedian()),
        "val_samples": int(vol.shape[0]),
    }


def _lr_lambda(total: int, warmup: int):
    def f(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        t = min(1.0, (step - warmup) / max(1, total - warmup))
        return 0.02 + 0.98 * 0.5 * (1.0 + math.cos(math.pi * t))

    return f


def train(args) -> dict:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    config = HeatmapVolumetricConfig(
        volume_aggregation=args.aggregation,
        volume_size=args.volume_size,
        evidence_blur_sigma=args.evidence_blur_sigma,
    )
    model = HeatmapVolumetricNet(config)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(args.steps, args.warmup))
    step = 0
    ckpt = out / "checkpoint.pth"
    if ckpt.exists() and not args.restart:
        blob = torch.load(ckpt, map_location="cpu", weights_only=False)
        model.load_state_dict(blob["model"])
        opt.load_state_dict(blob["optimizer"])
        sched.load_state_dict(blob["scheduler"])
        step = int(blob["step"])
    train_sim = EvidenceSimulator("01_01", max_views=args.max_views, rig_seed=args.seed)
    val_sim = EvidenceSimulator("01_03", max_views=args.max_views, rig_seed=args.seed + 1)
    val = [val_sim.batch(args.batch_size, seed=(args.seed, 10**6, i)) for i in range(args.val_batches)]
    log = (out / "log.jsonl").open("a")
    t0 = time.perf_counter()
    deadline = t0 + args.max_minutes * 60 if args.max_minutes else None

    def save():
        tmp = ckpt.with_suffix(".tmp")
        torch.save(
            {
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "step": step,
            },
            tmp,
        )
        tmp.replace(ckpt)

    if step == 0:
        log.write(json.dumps({"step": 0, **evaluate_batches(model, val)}) + "\n")
        log.flush()
    while step < args.steps:
        batch = train_sim.batch(args.batch_size, seed=(args.seed, step))
        gen = torch.Generator().manual_seed(args.seed * 1_000_003 + step)
        rotation = torch.rand(args.batch_size, generator=gen) * (2 * math.pi)
        terms = train_step(model, opt, batch, rotation, beta=args.beta)
        sched.step()
        step += 1
        if step % args.log_every == 0:
            rec = {
                "step": step,
                "lr": sched.get_last_lr()[0],
                "seconds": round(time.perf_counter() - t0, 1),
                **terms,
            }
            log.write(json.dumps(rec) + "\n")
            log.flush()
        if step % args.val_every == 0 or step == args.steps:
            log.write(json.dumps({"step": step, **evaluate_batches(model, val)}) + "\n")
            log.flush()
        if step % args.checkpoint_every == 0 or step == args.steps:
            save()
        if deadline and time.perf_counter() > deadline:
            save()
            log.write(json.dumps({"step": step, "stopped": "max_minutes"}) + "\n")
            break
    final = {"step": step, **evaluate_batches(model, val)}
    log.write(json.dumps({**final, "final": True}) + "\n")
    log.close()
    extra = {
        "steps": step,
        "seed": args.seed,
        "batch_size": args.batch_size,
        "train_motion": "01_01",
        **final,
    }
    save_heatmap_volumetric(model, out / "weights.pth", extra=extra)
    if args.export:
        Path(args.export).parent.mkdir(parents=True, exist_ok=True)
        save_heatmap_volumetric(model, args.export, extra=extra)
    return final


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m lt_core.training.evidence_train", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--max-views", type=int, default=8)
    ap.add_argument("--aggregation", default="softmax", choices=("softmax", "sum", "conf", "max"))
    ap.add_argument("--volume-size", type=int, default=32, help="voxels per side of the 2.5 m cube")
    ap.add_argument(
        "--evidence-blur-sigma",
        type=float,
        default=1.5,
        help="heatmap px; blur of the evidence before it is sampled (about 0.6 voxel)",
    )
    ap.add_argument("--lr", type=float, default=1e-3)  # the paper's volumetric learning rate
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--beta", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--log-every", type=int, default=5)
    ap.add_argument("--val-every", type=int, default=100)
    ap.add_argument("--val-batches", type=int, default=8)
    ap.add_argument("--checkpoint-every", type=int, default=25)
    ap.add_argument("--max-minutes", type=float, default=0.0, help="stop (and save) after this long")
    ap.add_argument("--export", default=None, help="also write the fp16 weights here")
    ap.add_argument("--restart", action="store_true", help="ignore an existing checkpoint")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    final = train(parse_args(argv))
    print(json.dumps(final))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
