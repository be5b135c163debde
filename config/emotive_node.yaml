# Parameters of emotive_node (every one; `emotive_node --help` prints the same table, from the
# settings schema emotive_stream/settings.py; a test keeps this file equal to it).
#   ros2 run emotive_ros emotive_node --ros-args -r __ns:=/event_camera --params-file emotive_node.yaml
# The key `/**:` applies to the node in any namespace and under any name (two cameras can share
# this file); to scope it to one node write its full name instead, e.g. `/cam1/emotive_node:`.
# Read-only parameters (topics, type, checkpoint, device, num_threads, precision, backend, queue_size,
# sensor_width, sensor_height) are fixed at start-up; the others can be changed at run time with `ros2 param set`.
# Topics are relative: run the node in the camera's namespace (ros-event-camera convention).
/**:
  ros__parameters:
    event_topic: events                      # <ns>/events (BEST_EFFORT, depth 1000); or remap `-r events:=...`
    event_type: ""                           # "" = EventPacket at once, switch to the publishers' type; else fixed
    camera_info_topic: camera_info           # <ns>/camera_info, intrinsics for scene flow ("" = none: nominal K)
    depth_topic: ""                          # 32FC1 (m) or 16UC1 (mm) depth for metric scene flow ("" = none)
    window_ms: 100                           # window length, 1..1000 ms (paper: 100 ms)
    hop_ms: 0                                # hop between windows, 0 = window_ms (no overlap)
    checkpoint: ""                           # "" = the embedded default model
    device: auto                             # auto, cpu, cuda, cuda:N (cuda without CUDA is refused at start)
    num_threads: 0                           # torch CPU threads; 0 = one per core
    precision: fp32                          # fp32, or bf16 (faster on AMX / AVX512-BF16 CPUs; bench/model.py)
    backend: torch                           # torch, or onnxruntime (the network in ONNX Runtime: CPU, fp32, streaming)
    iterations: 0                            # GRU iterations, 0 = the model's default (6)
    input_scale: auto                        # auto = the checkpoint's training size; or 0.125..1
    max_output_rate_hz: 0.0                  # outputs per second of sensor time, 0 = every window
    frame_id: ""                             # "" = the input's header.frame_id
    scene_flow_frame_id: ""                  # optical frame of ~/scene_flow ("" = frame_id)
    scene_flow_stride: 1                     # ~/scene_flow keeps every N-th pixel (organised H/N x W/N)
    flow_vis_max_flow: 0.0                   # ~/flow_vis wheel radius in px; 0 = per-frame maximum
    publish_empty: false                     # windows without events: false = nothing, true = zero motion
    queue_size: 2                            # windows waiting for the model; the oldest is dropped
    streaming: true                          # stateful inference: the previous window's voxel and features reused
    sub_steps: 1                             # K flow / motion_in_depth messages per window at t0 + j dt / K
    sensor_width: 0                          # px, read-only; 0 = from the messages (at most 2048)
    sensor_height: 0                         # px, read-only; 0 = from the messages (at most 2048)
