# The default pipeline for real cameras (the node's default too): BlazePose GHUM 2D joints on
# upright, undistorted person crops (person detector when tracking is lost, the subject chosen by
# cross-view consistency), then the paper's two triangulations, algebraic THEN volumetric: the
# confidence-weighted DLT places a 2.5 m cube at the pelvis, the evidence maps of all views are
# unprojected into it, aggregated (softmax) and read by a V2V (the coarse joints), and each joint is
# read again in a 400 mm cube of its own from the views that reach it (the fine stage).
# Load with PipelineConfig.from_yaml("config/pipeline/default.yaml"); its weights are built in
# (fetched from the mediapipe wheel by `make setup`), so no path is needed.
model: blazepose_vol_softmax   # blazepose_alg: the algebraic stage alone (half the CPU); blazepose_ransac:
                               # the RANSAC + Huber baseline on the same 2D joints
model_overrides: {}            # e.g. {min_view_confidence: 0.3, fine_cube_side: 0} (0: coarse stage only)
weights: shipped               # the preset's own weights (built in for blazepose_*)
device: cpu                    # or cuda, cuda:1
precision: auto                # bf16 autocast only where native; BlazePose's landmarks drift in bf16
min_views: 2
max_pad_px: 16                 # images up to 16 px narrower/shorter than calibrated: encoder crops, padded
coarse_pass: true              # person detector on whole frames when not tracking
track: true                    # crops from the previous 3D skeleton reprojected
min_tracked_joints: 12
min_tracked_confidence: 0.3
agreement_sigma: 0.05          # confidence: exp(-e^2 / 2 sigma^2), sigma = 0.05 x crop side
min_joint_confidence: 0.05
max_threads: null
# Geometric plausibility (lt_core.pipeline.plausibility): a joint is valid only inside the capture
# volume, in front of and agreeing with min(2, views) views, and with human bone lengths.
plausibility: true
capture_volume_m: null         # [xmin, ymin, zmin, xmax, ymax, zmax] in the world frame, m; null:
capture_margin_m: 10.0         # the box of the rig's camera centres enlarged by this, m
max_reprojection: 0.25         # a view supports a joint within this fraction of its crop side
bone_tolerance: 1.6            # a bone may be this factor off the person's scale ...
bone_slack_m: 0.08             # ... plus this, m
