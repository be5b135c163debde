# Parameters of emotive_node (ros2 run emotive_ros emotive_node --ros-args --params-file ...).
# Read-only parameters (topics, type, checkpoint, device, precision, num_threads, queue_size) are fixed at start-up;
# the others can be changed at run time with `ros2 param set`.
emotive_node:
  ros__parameters:
    event_topic: /event_camera/events        # event input (BEST_EFFORT, depth 1000)
    event_type: ""                           # "" = detect from the graph, else e.g. event_camera_msgs/msg/EventPacket
    camera_info_topic: /event_camera/camera_info  # intrinsics for scene flow ("" = none: nominal K)
    depth_topic: ""                          # 32FC1 (m) or 16UC1 (mm) depth for metric scene flow ("" = none)
    window_ms: 100                           # window length, 1..1000 ms (paper: 100 ms)
    hop_ms: 0                                # hop between windows, 0 = window_ms (no overlap)
    checkpoint: ""                           # "" = the embedded default model
    device: auto                             # auto, cpu, cuda, cuda:N
    num_threads: 0                           # torch CPU threads; 0 = one per core
    precision: fp32                          # fp32, or bf16 (faster on AMX / AVX512-BF16 CPUs; bench/model.py)
    iterations: 0                            # GRU iterations, 0 = the model's default (6)
    input_scale: 1.0                         # spatial scale of the model input, 0.125..1 (< 1: faster)
    max_output_rate_hz: 0.0                  # outputs per second of sensor time, 0 = every window
    frame_id: ""                             # "" = the input's header.frame_id
    publish_empty: false                     # windows without events: false = nothing, true = zero motion
    queue_size: 2                            # windows waiting for the model; the oldest is dropped
    streaming: true                          # stateful inference: the previous window's voxel and features reused
    sub_steps: 1                             # K flow / motion_in_depth messages per window at t0 + j dt / K
