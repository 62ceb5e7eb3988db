# Stage 2b of the shipped weights: the algebraic model with learned confidences, from the
# stage-1b 2D backbone (non-strict init: the confidence head starts from scratch); same steps and
# losses as stage 2a (live_alg_noconf.yaml).
#   lt-train --config config/models/live_alg.yaml
name: live_alg
model: live_alg
init_weights: runs/live_backbone_2d_aug/weights.pth
out_dir: runs/live_alg
seed: 0
device: auto
amp: auto             # bf16 where native (AMX / CUDA), else none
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
  every_nth_val: 1
  num_workers: 1
  min_views: 2
  box_jitter: true
  p_whole_frame: 0.1
