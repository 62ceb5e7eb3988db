# Stage 2a of the shipped weights (README "Default weights"): the algebraic model without
# confidences, from the stage-1b 2D backbone (config/models/live_backbone_2d_aug.yaml), with the paper's
# soft-MSE triangulation loss. Stage 2b (live_alg.yaml) starts from the same backbone and runs as
# many steps, so the two differ only by the learned confidences, as in the paper.
#   lt-train --config config/models/live_alg_noconf.yaml
name: live_alg_noconf
model: live_alg_noconf
init_weights: runs/live_backbone_2d_aug/weights.pth
out_dir: runs/live_alg_noconf
seed: 0
device: auto
amp: auto             # bf16 where native (AMX: 1.5-2x faster steps than fp32), else none
batch_size: 8
epochs: 100           # bounded by max_steps
max_steps: 600
lr: 5.0e-5            # fine-tuning the stage-1 backbone with the triangulation loss (3e-4 diverged)
lr_schedule: cosine
warmup_steps: 50
loss_2d_weight: 1.0   # soft-argmax 2D L1 (crop px)
heatmap_loss_weight: 10.0  # keeps the stage-1 heatmaps sharp
soft_mse_threshold: 400.0
log_every: 20
checkpoint_every: 200
val_every: 300
val_max_samples: 150
data:
  root: data/synth/train_aug
  val_root: data/synth/test   # the held-out motion 01_03, never mixed with training
  every_nth_val: 1            # the test set is rendered at every 5th frame already
  num_workers: 1
  min_views: 2
  box_jitter: true
  p_whole_frame: 0.1  # the live pipeline's coarse pass feeds whole letterboxed frames
