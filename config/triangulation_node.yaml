# Defaults of triangulation_node (learnable_triangulation). Use with
#   ros2 run learnable_triangulation triangulation_node --ros-args --params-file triangulation_node.yaml
# or through launch/triangulation.launch.py. Lengths in metres, times in seconds.
/**:
  ros__parameters:
    # Camera names: {camera} in the topic patterns, and the names looked up in the rig.
    cameras: [cam0, cam1, cam2, cam3]
    image_topic: /{camera}/image_raw
    camera_info_topic: /{camera}/camera_info
    image_transport: raw          # raw | compressed (<image_topic>/compressed)
    rectified: false              # true: images are rectified, intrinsics from CameraInfo P
    # Extrinsics by camera name: a rig file (.toml anipose/Pose2Sim, .yaml OpenCV/ROS) and/or a
    # latched lt_msgs/CameraRig topic (the latest rig wins). '' disables either.
    rig_file: ""
    rig_topic: /camera_rig
    world_frame: world
    # Model: lt_core preset. blazepose_vol_softmax (the default): real cameras, BlazePose GHUM 2D
    # joints on upright person crops, the confidence-weighted DLT then the volumetric triangulation
    # (weights built in: BlazePose's from the mediapipe wheel, the V2V's in lt_core);
    # blazepose_alg the algebraic stage alone (about half the CPU: on 2 cores it keeps 10 Hz, the
    # default 6 Hz); blazepose_ransac the RANSAC baseline; live_* were trained on the renderer only.
    # weights: shipped = the preset's shipped weights (live_alg, live_alg_noconf, live_vol_softmax;
    # built in for blazepose_*), random = seeded random init (timing/tests only), or a file.
    model: blazepose_vol_softmax
    weights: shipped
    device: cpu
    precision: auto               # auto (bf16 where the CPU/GPU has native bf16, else fp32) | fp32 | bf16
    num_threads: 0                # torch threads, 0 = one per core; fewer leave cores to drivers
    decode_threads: 1             # threads decoding a set's images; 1 = the decoding thread alone
    reduced_decoding: true        # while tracking, JPEGs decoded at 1/2..1/8 where the crop keeps its detail
    model_process: true           # the model in a child process (its own GIL); false = threads of the node
    method: ""                    # '' = the preset's; ransac | algebraic | volumetric
    min_views: 2
    # Several people: at most max_people per set, each with a track id on ~/people; a new person
    # is published once seen in track_birth_frames consecutive sets. Both fixed at start.
    max_people: 8
    track_birth_frames: 3
    # Synchronisation: a set's stamp spread is strictly below sync_slop (> 0, as message_filters;
    # keep it below half the frame period).
    sync_slop: 0.02
    sync_queue_size: 10
    max_rate: 0.0                 # output cap in Hz, 0 = none
    publish_markers: true
    # A camera silent this long is missing; one whose stamps fit no set for this long is stale
    # (left out until they fit again); the others carry on.
    camera_timeout: 1.0
    # One-Euro smoothing of the joints, per person track (a new track starts afresh).
    temporal_filter: false
    filter_min_cutoff: 1.0        # Hz
    filter_beta: 0.0              # 1/m
    pipeline_config: ""           # optional lt_core PipelineConfig YAML (advanced settings)
