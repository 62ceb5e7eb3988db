# Stage 1 of the shipped weights (README "Default weights"): the 2D backbone, from scratch, with the
# "simple baselines" heatmap loss only. It stands in for the COCO-pretrained backbone the paper
# starts from; stages 2-4 start from it.
#   lt-synth --out data/synth/train --motion 01_01 --rig h36m --num-rigs 12 --every-nth 3 --seed 0 --image-size 500 500
#   lt-synth --out data/synth/test  --motion 01_03 --rig h36m --num-rigs 2  --every-nth 5 --seed 1 --image-size 500 500
#   lt-train --config config/models/live_backbone_2d.yaml
name: live_backbone_2d
model: live_alg_noconf
out_dir: runs/live_backbone_2d
seed: 0
device: auto
amp: auto             # bf16 where native (AMX: 1.5-2x faster steps than fp32), else none
batch_size: 8
epochs: 100           # bounded by max_steps
max_steps: 1800
lr: 1.0e-3            # from scratch, as simple baselines trains its heatmaps
lr_schedule: cosine
warmup_steps: 50
triangulation_loss_weight: 0.0
heatmap_loss_weight: 10.0
heatmap_sigma: 1.5
log_every: 20
checkpoint_every: 200
val_every: 600
val_max_samples: 150
data:
  root: data/synth/train
  val_root: data/synth/test   # the held-out motion 01_03, never mixed with training
  every_nth_val: 1            # the test set is rendered at every 5th frame already
  num_workers: 1
  min_views: 2
  box_jitter: true
  p_whole_frame: 0.1  # the live pipeline's coarse pass feeds whole letterboxed frames
