# Stage 1b of the shipped weights: the stage-1 2D backbone (live_backbone_2d.yaml) fine-tuned on
# poses the capture lacks: the training motion rendered again with other people and scenes (seed 2),
# every frame's limbs turned at random (20 deg std) and half of the frames mirrored left-right
# (lt_core.synth.poses). Stage 1 alone reached ~50 mm on its training batches but 128 mm on the
# held-out motion; this stage is aimed at that gap. Stages 2-3 start from it.
#   lt-synth --out data/synth/train_aug --motion 01_01 --rig h36m --num-rigs 12 --every-nth 3 --seed 2 \
#            --image-size 500 500 --mirror-prob 0.5 --pose-jitter-deg 20
#   lt-train --config config/models/live_backbone_2d_aug.yaml
name: live_backbone_2d_aug
model: live_alg_noconf
init_weights: runs/live_backbone_2d/weights.pth
out_dir: runs/live_backbone_2d_aug
seed: 0
device: auto
amp: auto             # bf16 where native (AMX / CUDA), else none
batch_size: 8
epochs: 100           # bounded by max_steps
max_steps: 1000
lr: 5.0e-4            # half of stage 1's: a fine-tune, not a restart
lr_schedule: cosine
warmup_steps: 50
triangulation_loss_weight: 0.0
heatmap_loss_weight: 10.0
heatmap_sigma: 1.5
log_every: 20
checkpoint_every: 200
val_every: 500
val_max_samples: 150
data:
  root: data/synth/train_aug
  val_root: data/synth/test   # the held-out motion 01_03, never mixed with training
  every_nth_val: 1
  num_workers: 1
  min_views: 2
  box_jitter: true
  p_whole_frame: 0.1
