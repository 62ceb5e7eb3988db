# lt-train --config config/models/live_alg_noconf.yaml
# Data: lt-synth --out data/synth/train --motion 01_01 --rig h36m --num-rigs 8 --frames 400
#       lt-synth --out data/synth/test  --motion 01_03 --rig h36m --num-rigs 2  --frames 200 --seed 1
name: live_alg_noconf
model: live_alg_noconf
out_dir: runs/live_alg_noconf
seed: 0
device: auto
amp: none
batch_size: 8
epochs: 10
lr: 1.0e-4            # no pretrained backbone here: higher than the paper's 1e-5 fine-tuning rate
soft_mse_threshold: 400.0
log_every: 20
data:
  root: data/synth/train
  val_root: data/synth/test   # the held-out motion 01_03, never mixed with training
  every_nth_val: 5
  min_views: 2
  box_jitter: true
  p_whole_frame: 0.1  # the live pipeline's coarse pass feeds whole letterboxed frames
