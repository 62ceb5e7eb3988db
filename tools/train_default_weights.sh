#!/usr/bin/env bash
# The exact recipe of the shipped default weights (core/lt_core/data/weights/): data, the three
# training stages, fp16 export, training logs copied next to the README's figures, evaluation.
# Resumable: a stage with a finished run (weights.pth) is skipped, an interrupted one resumes
# from its checkpoint. Usage: tools/train_default_weights.sh   (after tools/setup.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
set +u; source tools/env.sh; set -u  # ROS setup scripts read unset variables

[ -f data/synth/test/human36m-multiview-labels-GTbboxes.npy ] || \
  lt-synth --out data/synth/test --motion 01_03 --rig h36m --num-rigs 2 --every-nth 5 --seed 1 --image-size 500 500 --overwrite
[ -f data/synth/train/human36m-multiview-labels-GTbboxes.npy ] || \
  lt-synth --out data/synth/train --motion 01_01 --rig h36m --num-rigs 12 --every-nth 3 --seed 0 --image-size 500 500 --overwrite
# The training motion again with other people and scenes, limbs turned at random, half mirrored.
[ -f data/synth/train_aug/human36m-multiview-labels-GTbboxes.npy ] || \
  lt-synth --out data/synth/train_aug --motion 01_01 --rig h36m --num-rigs 12 --every-nth 3 --seed 2 --image-size 500 500 \
    --mirror-prob 0.5 --pose-jitter-deg 20 --overwrite

# 1: 2D backbone; 1b: fine-tuned on the varied poses; 2a/2b: algebraic without/with confidences
# from 1b; 3: volumetric from 2b.
STAGES=(live_backbone_2d live_backbone_2d_aug live_alg_noconf live_alg live_vol_softmax)
for stage in "${STAGES[@]}"; do
  [ -f "runs/$stage/weights.pth" ] || lt-train --config "config/models/$stage.yaml"
done

mkdir -p core/lt_core/data/weights docs/training
for preset in live_alg_noconf live_alg live_vol_softmax; do
  # The recipe (re)makes the shipped weights: replacing them is its job.
  python -m lt_core.models.weights export "runs/$preset/weights.pth" "core/lt_core/data/weights/$preset.pth" --half --overwrite
done
for stage in "${STAGES[@]}"; do
  cp "runs/$stage/train_log.jsonl" "docs/training/$stage.train_log.jsonl"
  cp "runs/$stage/config.json" "docs/training/$stage.config.json"
done

# The README's table (every rendered frame: every 5th of the motion) and camera sweep (every
# 50th frame, 2 random subsets per camera count): the held-out motion, the Human3.6M cameras.
W=core/lt_core/data/weights
METHODS=(--method ransac=live_ransac:$W/live_alg_noconf.pth
         --method algebraic_noconf=live_alg_noconf:$W/live_alg_noconf.pth
         --method algebraic=live_alg:$W/live_alg.pth
         --method volumetric_softmax=live_vol_softmax:$W/live_vol_softmax.pth)
lt-eval --data data/synth/test --every-nth 1 --out docs/results --overwrite "${METHODS[@]}"
lt-eval --data data/synth/test --every-nth 10 --sweep --subsets-per-count 2 --out docs/results/sweep --overwrite \
  "${METHODS[@]}"
python -m lt_core.training.curves --out docs/training/learning_curves.png \
  --title "shipped weights: training motion 01_01 vs held-out 01_03" \
  runs/live_backbone_2d/train_log.jsonl runs/live_backbone_2d_aug/train_log.jsonl runs/live_alg_noconf/train_log.jsonl runs/live_alg/train_log.jsonl \
  runs/live_vol_softmax/train_log.jsonl
