# The published Human3.6M volumetric model (ResNet-152, 384x384 crops, 64^3 cube, mm).
# Needs the published checkpoint (human36m_vol_softmax_10-08-2019 .../0040/weights.pth); a GPU
# is advisable (about 3 s per 4-view frame on 2 CPU cores in fp32).
model: paper_h36m_vol_softmax
model_overrides: {}
weights: random                # shipped | random | a weights file (a published checkpoint)
device: cpu
precision: auto                # bf16 where native (about 3x faster on AMX CPUs), else fp32
min_views: 2
box_margin: 1.25
min_box_size: 32.0
coarse_pass: true
track: true
min_tracked_joints: 12
min_tracked_confidence: 0.3
agreement_sigma: 0.05
min_joint_confidence: 0.05
max_threads: null
