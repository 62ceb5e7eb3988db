# lt-train --config config/models/live_vol_softmax.yaml  (after live_alg: its backbone seeds this one)
name: live_vol_softmax
model: live_vol_softmax
init_weights: runs/live_alg/weights.pth
out_dir: runs/live_vol_softmax
seed: 0
device: auto
amp: none
batch_size: 4
epochs: 10
lr: 1.0e-4            # backbone
lr_volume: 1.0e-3     # 1x1 feature conv and V2V, as in the paper
volumetric_beta: 0.01
pelvis_source: gt
pelvis_jitter_mm: 100.0
log_every: 20
data:
  root: data/synth/train
  val_root: data/synth/test   # the held-out motion 01_03, never mixed with training
  every_nth_val: 5
  min_views: 2
  box_jitter: true
  cube_rotation: true
