"""Training loop for the algebraic and volumetric models (``lt-train``).

As in the paper: Adam; the algebraic model with the soft MSE loss (threshold (20 cm)^2); the
volumetric model with L1 + beta x the cross-entropy of its 3D heatmap at the true joints, a
separate (higher) learning rate for the volumetric part, and the cube rotated at random about the
vertical axis. Samples with one view use pelvis-relative coordinates. The volumetric model can be
seeded from a trained algebraic one (``init_weights``, non-strict: the backbone carries over).
Which 3D loss a method trains with comes from its ``lt_core.models.METHOD_SPECS`` entry
(``training_loss``), whether it gets a cube to rotate from its net's ``NET_SPECS`` entry
(``uses_cube``): nothing here tests method names.

Runs on CPU or CUDA, with optional bf16/fp16 autocast (``amp: auto``: bf16 where the device
computes it natively, see ``lt_core.precision``), and across processes with
``torchrun --nproc_per_node N -m lt_core.training.cli --config ...`` (DistributedDataParallel;
gloo on CPU, NCCL on CUDA). Everything a run writes goes to ``out_dir``: ``train_log.jsonl``
(one JSON object per logged step and validation), ``checkpoints/last.pth`` (model, optimiser,
scaler, step, epoch, data order position and RNG states: a resumed run continues exactly) and
``weights.pth`` (the final weights, ``load_weights`` format).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Subset

from ..datasets.augment import Augmentation
from ..datasets.h36m_format import LABELS_FILENAME
from ..datasets.human36m import Human36MMultiView
from ..datasets.multiview import collate_multiview
from ..geometry import volume_values_at
from ..geometry.projection import pixel_rescale_matrix, project_points
from ..losses import heatmap_mse_loss, keypoints_2d_loss, soft_mse_loss, volumetric_loss
from ..metrics import mpjpe, mpjpe_relative
from ..models import build_model, get_config, load_weights, method_spec, net_spec, save_weights
from ..precision import resolve_precision
from .config import TrainConfig

CHECKPOINT = "checkpoints/last.pth"


@dataclass
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def _init_distributed(device: torch.device) -> DistInfo:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def _device(name: str, info_local_rank: int = 0) -> torch.device:
    if name == "auto":
        return torch.device(f"cuda:{info_local_rank}" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _rng_state() -> dict:
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def _set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def _order(num_samples: int, seed: int, epoch: int, info: DistInfo) -> list[int]:
    """This rank's sample order for ``epoch``: a seeded permutation, split across ranks."""
    perm = torch.randperm(num_samples, generator=torch.Generator().manual_seed(seed * 1000 + epoch)).tolist()
    per_rank = math.ceil(num_samples / info.world_size)
    perm += perm[: per_rank * info.world_size - num_samples]  # pad so every rank steps equally
    return perm[info.rank :: info.world_size]


def build_datasets(cfg: TrainConfig, model_config) -> tuple[Human36MMultiView, Human36MMultiView | None]:
    data = cfg.data
    labels = data.labels or os.path.join(data.root, LABELS_FILENAME)
    from ..datasets.h36m_format import load_labels

    all_subjects = list(load_labels(labels)["subject_names"])
    val_subjects = list(data.val_subjects)
    held_out_here = [] if data.val_root else val_subjects  # subjects of this root kept for validation
    train_subjects = list(data.train_subjects) or [s for s in all_subjects if s not in held_out_here]
    uses_cube = net_spec(model_config).uses_cube
    augment = Augmentation(
        random_views=True,
        min_views=data.min_views,
        max_views=data.max_views,
        p_jitter=0.5 if data.box_jitter else 0.0,
        p_whole_frame=data.p_whole_frame,
        cube_rotation=uses_cube and data.cube_rotation,  # a rotation only means something to a cube
    )
    common = dict(config=model_config, undistorted=data.undistorted)
    train = Human36MMultiView(
        data.root,
        labels,
        train_subjects,
        every_nth_frame=data.every_nth_train,
        augment=augment,
        seed=cfg.seed,
        **common,
    )
    val = None
    if data.val_root:
        val_labels = data.val_labels or os.path.join(data.val_root, LABELS_FILENAME)
        val = Human36MMultiView(
            data.val_root,
            val_labels,
            val_subjects or None,
            every_nth_frame=data.every_nth_val,
            exclude_damaged=data.exclude_damaged_val,
            **common,
        )
    elif val_subjects:
        val = Human36MMultiView(
            data.root,
            labels,
            val_subjects,
            every_nth_frame=data.every_nth_val,
            exclude_damaged=data.exclude_damaged_val,
            **common,
        )
    return train, val


def _param_groups(model, cfg: TrainConfig):
    volume, rest = [], []
    for name, p in model.named_parameters():
        (volume if name.startswith(("process_features", "volume_net")) else rest).append(p)
    groups = [{"params": rest, "lr": cfg.lr, "name": "backbone"}]
    if volume:
        groups.append({"params": volume, "lr": cfg.lr_volume, "name": "volume"})
    return groups


def learning_rate_factor(cfg: TrainConfig, step: int, total: int) -> float:
    """Multiplier of the configured learning rates at optimiser step ``step`` (0-based) of ``total``:
    a linear warm-up over ``warmup_steps``, then constant or a cosine decay to ``lr_final_factor``.
    A pure function of the step, so a resumed run follows the same schedule."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    if cfg.lr_schedule == "constant":
        return 1.0
    span = max(1, total - cfg.warmup_steps)
    progress = min(1.0, (step - cfg.warmup_steps) / span)
    return cfg.lr_final_factor + (1.0 - cfg.lr_final_factor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def _set_learning_rates(optimizer, cfg: TrainConfig, step: int, total: int) -> None:
    factor = learning_rate_factor(cfg, step, total)
    for group in optimizer.param_groups:
        group["lr"] = (cfg.lr_volume if group.get("name") == "volume" else cfg.lr) * factor


def _to(batch: dict, device: torch.device) -> dict:
    return {
        k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()
    }


def _soft_mse_term(out, batch: dict, relative: torch.Tensor, cfg: TrainConfig) -> torch.Tensor:
    """The algebraic model's soft MSE of the 3D joints (threshold ``soft_mse_threshold``)."""
    gt, valid = batch["keypoints_3d"], batch["keypoints_valid"]
    return soft_mse_loss(out.keypoints_3d, gt, valid, threshold=cfg.soft_mse_threshold, relative=relative)


def _volumetric_term(out, batch: dict, relative: torch.Tensor, cfg: TrainConfig) -> torch.Tensor:
    """The volumetric model's L1 + ``volumetric_beta`` x cross-entropy of the 3D heatmaps at the
    true joints (read from the volumes the forward pass returned)."""
    gt, valid = batch["keypoints_3d"], batch["keypoints_valid"]
    p_gt = volume_values_at(out.volumes, out.cube_coords, gt.to(out.cube_coords.dtype))
    return volumetric_loss(out.keypoints_3d, gt, valid, p_gt, beta=cfg.volumetric_beta, relative=relative)


# ``MethodSpec.training_loss`` -> (output, batch, relative (B,) bool, cfg) -> the 3D loss.
TRIANGULATION_LOSSES = {"soft_mse": _soft_mse_term, "l1_volume_ce": _volumetric_term}


def _unwrap(model):
    return getattr(model, "module", model)  # DDP wraps the model


def training_loss_of(model):
    """The 3D loss function of ``model``'s method (``build_model`` nets carry ``model.config``).

    Raises:
        ValueError: the method has nothing to train (the RANSAC baseline).
    """
    method = _unwrap(model).config.method
    name = method_spec(method).training_loss
    if name is None:
        raise ValueError(
            f"the {method} method has no trainable triangulation: train an algebraic model's backbone"
        )
    return TRIANGULATION_LOSSES[name]


def compute_loss(model, batch: dict, cfg: TrainConfig, generator: torch.Generator | None = None):
    """(loss, predictions (B, J, 3)) for one batch, the paper's loss for ``model``'s method.

    A net that centres a cube (``uses_cube``) gets the ground-truth pelvis plus Gaussian jitter of
    ``pelvis_jitter_mm`` (``pelvis_source: gt``) and the batch's ``cube_rotation``; the other nets
    ignore both.
    """
    images, proj, mask = batch["images"], batch["proj_matrices"], batch["view_mask"]
    gt, valid = batch["keypoints_3d"], batch["keypoints_valid"]
    relative = mask.sum(dim=1) == 1  # one view: pelvis-relative loss
    net = _unwrap(model)
    pelvis = None
    # Drawn only for a cube: the other nets ignore the pelvis, and the generator's stream stays
    # what it was for them.
    if net.uses_cube and cfg.pelvis_source == "gt":
        jitter = torch.randn(batch["pelvis"].shape, generator=generator) * cfg.pelvis_jitter_mm
        pelvis = batch["pelvis"] + jitter.to(batch["pelvis"])
    out = model(images, proj, pelvis=pelvis, view_mask=mask, cube_rotation=batch.get("cube_rotation"))
    loss = cfg.triangulation_loss_weight * training_loss_of(model)(out, batch, relative, cfg)
    if cfg.loss_2d_weight > 0 or cfg.heatmap_loss_weight > 0:
        convention = getattr(net, "pixel_convention", "exact")
        loss = loss + _losses_2d(out, gt, valid, proj, mask, images.shape[-2:], cfg, convention)
    return loss, out.keypoints_3d


def _losses_2d(out, gt, valid, proj, view_mask, image_hw, cfg: TrainConfig, convention: str) -> torch.Tensor:
    """The 2D terms: L1 of the soft-argmax joints in crop pixels and the heatmap MSE, against the
    ground truth projected into each crop, counting the joints that a view sees in front of it and
    inside (or just outside) its crop."""
    with torch.autocast(out.keypoints_2d.device.type, enabled=False):
        # (B, V, 1, 3, 4) against (B, 1, J, 3): every joint in every view
        target, depth = project_points(proj.double()[:, :, None], gt.double()[:, None], return_depth=True)
        H, W = image_hw
        margin = 0.1 * max(H, W)
        inside = (
            (target[..., 0] > -margin)
            & (target[..., 0] < W + margin)
            & (target[..., 1] > -margin)
            & (target[..., 1] < H + margin)
        )
        weights = view_mask[..., None] & valid.bool()[:, None] & (depth > 0) & inside
        loss = torch.zeros((), device=out.keypoints_2d.device)
        if cfg.loss_2d_weight > 0:
            loss = loss + cfg.loss_2d_weight * keypoints_2d_loss(
                out.keypoints_2d.float(), target.float(), weights
            )
        if cfg.heatmap_loss_weight > 0:
            h, w = out.heatmaps.shape[-2:]
            # crop pixels -> heatmap pixels: the affine rescale of the model's own convention
            scale = pixel_rescale_matrix(w / W, h / H, convention, dtype=torch.float64, device=proj.device)
            target_hm = target @ scale[:2, :2].T + scale[:2, 2]
            loss = loss + cfg.heatmap_loss_weight * heatmap_mse_loss(
                out.heatmaps.float(), target_hm.float(), weights, sigma=cfg.heatmap_sigma
            )
        return loss


@torch.no_grad()
def evaluate(model, dataset, cfg: TrainConfig, device, info: DistInfo, max_samples=None) -> dict:
    """MPJPE (absolute and pelvis-relative, mm) of ``model`` on ``dataset``, all ranks together.

    With ``pelvis_source: gt`` the ground-truth pelvis goes to the model (a cube centre for the
    volumetric net, ignored by the others); else the model finds its own.
    """
    model.eval()
    indices = list(range(len(dataset)))[: max_samples or None][info.rank :: info.world_size]
    loader = DataLoader(
        Subset(dataset, indices),
        batch_size=cfg.batch_size,
        collate_fn=collate_multiview,
        num_workers=cfg.data.num_workers,
    )
    preds, gts = [], []
    for batch in loader:
        batch = _to(batch, device)
        pelvis = batch["pelvis"] if cfg.pelvis_source == "gt" else None
        with _autocast(cfg, device):
            out = model(batch["images"], batch["proj_matrices"], pelvis=pelvis, view_mask=batch["view_mask"])
        preds.append(out.keypoints_3d.float().cpu())
        gts.append(
            torch.where(batch["keypoints_valid"][..., None], batch["keypoints_3d"], torch.nan).float().cpu()
        )
    model.train()
    num_joints = _unwrap(model).num_joints
    pred = torch.cat(preds) if preds else torch.zeros(0, num_joints, 3)
    gt = torch.cat(gts) if gts else torch.zeros(0, num_joints, 3)
    if info.world_size > 1:
        pred, gt = _gather(pred, device), _gather(gt, device)
    return {
        "mpjpe_mm": mpjpe(pred.numpy(), gt.numpy()),
        "mpjpe_rel_mm": mpjpe_relative(pred.numpy(), gt.numpy()),
        "samples": int(pred.shape[0]),
    }


def _gather(t: torch.Tensor, device) -> torch.Tensor:
    sizes = [torch.zeros(1, dtype=torch.long, device=device) for _ in range(dist.get_world_size())]
    dist.all_gather(sizes, torch.tensor([t.shape[0]], device=device))
    n = int(max(s.item() for s in sizes))
    padded = torch.full((n,) + t.shape[1:], float("nan"), device=device)
    padded[: t.shape[0]] = t.to(device)
    out = [torch.empty_like(padded) for _ in sizes]
    dist.all_gather(out, padded)
    return torch.cat([o[: int(s.item())] for o, s in zip(out, sizes)]).cpu()


def _autocast(cfg: TrainConfig, device: torch.device):
    amp = cfg.amp
    if amp == "auto":  # bf16 where the device computes it natively, else none
        amp = "bf16" if resolve_precision("auto", device) == "bf16" else "none"
    if amp == "none":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16 if amp == "bf16" else torch.float16)


def train(cfg: TrainConfig, *, resume: bool = True, progress: bool = True) -> dict:
    """Train as ``cfg`` says; returns a summary (steps, last losses, last validation)."""
    cfg.validate()
    device = _device(cfg.device)
    info = _init_distributed(device)
    if info.world_size > 1 and device.type == "cuda":
        device = torch.device(f"cuda:{info.local_rank}")
        torch.cuda.set_device(device)
    out_dir = Path(cfg.out_dir)
    ckpt_path = out_dir / CHECKPOINT
    if out_dir.exists() and any(out_dir.iterdir()) and not (resume and ckpt_path.is_file()):
        raise FileExistsError(
            f"{out_dir} is not empty and holds no checkpoint to resume: choose another out_dir"
        )
    _seed_everything(cfg.seed + info.rank)

    model_config = get_config(cfg.model, **cfg.model_overrides)
    model = build_model(model_config)
    training_loss_of(model)  # fail before any data is read for a method with nothing to train
    if cfg.init_weights and not ckpt_path.is_file():
        load_weights(model, cfg.init_weights, strict=False)
    model.to(device).train()
    train_set, val_set = build_datasets(cfg, model_config)
    optimizer = torch.optim.Adam(_param_groups(model, cfg))
    scaler = torch.amp.GradScaler(device.type, enabled=cfg.amp == "fp16")
    step, epoch, position = 0, 0, 0
    loss_generator = torch.Generator().manual_seed(cfg.seed * 7919 + info.rank)
    if resume and ckpt_path.is_file():
        state = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scaler.load_state_dict(state["scaler"])
        step, epoch, position = state["step"], state["epoch"], state["position"]
        _set_rng_state(state["rng"][info.rank] if info.rank < len(state["rng"]) else state["rng"][0])
        loss_generator.set_state(state["loss_generator"][min(info.rank, len(state["loss_generator"]) - 1)])
    net = model
    if info.world_size > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )
    if info.is_main:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
    log = _Log(out_dir / "train_log.jsonl", info.is_main)

    def save_checkpoint():
        rng = [_rng_state()]
        gen = [loss_generator.get_state()]
        if info.world_size > 1:
            rng_all, gen_all = [None] * info.world_size, [None] * info.world_size
            dist.all_gather_object(rng_all, rng[0])
            dist.all_gather_object(gen_all, gen[0])
            rng, gen = rng_all, gen_all
        if info.is_main:
            ckpt_path.parent.mkdir(parents=True, exist_ok=True)
            tmp = ckpt_path.with_suffix(".tmp")
            torch.save(
                {
                    "model": model.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "scaler": scaler.state_dict(),
                    "step": step,
                    "epoch": epoch,
                    "position": position,
                    "rng": rng,
                    "loss_generator": gen,
                    "config": cfg.to_dict(),
                },
                tmp,
            )
            os.replace(tmp, ckpt_path)  # never a half-written checkpoint

    steps_per_epoch = math.ceil(len(_order(len(train_set), cfg.seed, 0, info)) / cfg.batch_size)
    total = min(cfg.epochs * steps_per_epoch, cfg.max_steps or 1 << 62)
    bar = _progress(total, step, progress and info.is_main)
    last = {}
    t0 = time.perf_counter()
    while epoch < cfg.epochs and step < total:
        train_set.set_epoch(epoch)
        order = _order(len(train_set), cfg.seed, epoch, info)
        # The batches left in this epoch, in the seeded order: resuming mid-epoch starts where the
        # checkpoint stopped, and the per-sample augmentation is seeded by (seed, epoch, index).
        batches = [order[i : i + cfg.batch_size] for i in range(position, len(order), cfg.batch_size)]
        loader = DataLoader(
            train_set, batch_sampler=batches, collate_fn=collate_multiview, num_workers=cfg.data.num_workers
        )
        for batch in loader:
            if step >= total:
                break
            _set_learning_rates(optimizer, cfg, step, total)
            batch = _to(batch, device)
            with _autocast(cfg, device):
                loss, pred = compute_loss(net, batch, cfg, loss_generator)
            optimizer.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.step(optimizer)
            scaler.update()
            position += cfg.batch_size
            step += 1
            bar.update(1)
            if step % cfg.log_every == 0 or step == total:
                with torch.no_grad():
                    err = mpjpe(
                        pred.detach().float().cpu().numpy(),
                        batch["keypoints_3d"].cpu().numpy(),
                        batch["keypoints_valid"].cpu().numpy(),
                    )
                last = {
                    "step": step,
                    "epoch": epoch,
                    "loss": float(loss.detach()),
                    "train_mpjpe_mm": err,
                    "time_s": round(time.perf_counter() - t0, 2),
                }
                log.write(last)
                bar.set_postfix(loss=f"{last['loss']:.3g}", mpjpe=f"{err:.1f}")
            if cfg.checkpoint_every and step % cfg.checkpoint_every == 0:
                save_checkpoint()
            if cfg.val_every and step % cfg.val_every == 0 and val_set is not None:
                log.write(
                    {
                        "step": step,
                        "val": evaluate(net, val_set, cfg, device, info, cfg.val_max_samples),
                    }
                )
        if position >= len(order):
            epoch, position = epoch + 1, 0
            if not cfg.val_every and val_set is not None:
                log.write(
                    {
                        "step": step,
                        "epoch": epoch,
                        "val": evaluate(net, val_set, cfg, device, info, cfg.val_max_samples),
                    }
                )
        save_checkpoint()
    bar.close()
    summary = {"steps": step, "epochs_done": epoch, "last": last}
    if val_set is not None:
        summary["val"] = evaluate(net, val_set, cfg, device, info, cfg.val_max_samples)
        log.write({"step": step, "final_val": summary["val"]})
    if info.is_main:
        save_weights(
            model,
            out_dir / "weights.pth",
            metadata={"preset": cfg.model, "overrides": cfg.model_overrides, "steps": step},
            overwrite=True,
        )
    return summary


class _Log:
    def __init__(self, path: Path, enabled: bool):
        self.path, self.enabled = path, enabled

    def write(self, record: dict) -> None:
        if self.enabled:
            with self.path.open("a") as f:
                f.write(json.dumps(record) + "\n")


def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, desc="train", dynamic_ncols=True)
