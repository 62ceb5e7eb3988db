# Inference pipeline settings for live use on a CPU (lt_core.pipeline.PipelineConfig).
# Load with PipelineConfig.from_yaml("config/pipeline/live.yaml").
model: live_vol_softmax        # preset name, see lt_core.models.list_presets()
model_overrides: {}            # preset fields to change, e.g. {volume_size: 24}
weights: random                # shipped | random (a random init: timing only) | a weights file
device: cpu                    # or cuda, cuda:1
precision: auto                # bf16 autocast where native (AMX/AVX512-BF16 CPUs, CUDA), else fp32
min_views: 2
box_margin: 1.25               # person box = 1.25 x the extent of the reprojected joints
min_box_size: 32.0             # pixels
coarse_pass: true              # whole-frame pass to find the person when not tracking
track: true                    # boxes and cube centre from the previous frame
min_tracked_joints: 12
min_tracked_confidence: 0.3
agreement_sigma: 0.05          # confidence: exp(-e^2 / 2 sigma^2), sigma = 0.05 x box side
min_joint_confidence: 0.05
max_threads: null
