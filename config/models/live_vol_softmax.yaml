# Stage 3 of the shipped weights: the volumetric model seeded from the algebraic one (its
# backbone carries over, as in the paper; the 1x1 feature conv and V2V start from scratch).
#   lt-train --config config/models/live_vol_softmax.yaml
name: live_vol_softmax
model: live_vol_softmax
init_weights: runs/live_alg/weights.pth
out_dir: runs/live_vol_softmax
seed: 0
device: auto
amp: auto             # bf16 where native (AMX / CUDA), else none
batch_size: 4
epochs: 100           # bounded by max_steps
max_steps: 2000
lr: 1.0e-4            # backbone
lr_volume: 1.0e-3     # 1x1 feature conv and V2V, as in the paper
lr_schedule: cosine
warmup_steps: 50
loss_2d_weight: 1.0   # keeps the heatmaps that place the cube at inference
heatmap_loss_weight: 10.0
volumetric_beta: 0.01
pelvis_source: gt
pelvis_jitter_mm: 100.0
log_every: 20
checkpoint_every: 100
val_every: 500
val_max_samples: 150
data:
  root: data/synth/train_aug
  val_root: data/synth/test   # the held-out motion 01_03, never mixed with training
  every_nth_val: 1
  num_workers: 1
  min_views: 2
  box_jitter: true
  cube_rotation: true
