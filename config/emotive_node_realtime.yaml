# Real-time profile of emotive_node: live 640x480 input on 2 CPU cores with the embedded default model
# (ros2 run emotive_ros emotive_node --ros-args --params-file config/emotive_node_realtime.yaml).
# Only the settings that differ from config/emotive_node.yaml; measured in docs/benchmarks.md
# ("Real-time profile": bench/realtime.py for accuracy and per-window time, bench/node.py for the node).
/**:
  ros__parameters:
    streaming: true        # previous window's voxel and feature map reused (one encoder pass per window)
    iterations: 1          # docs/benchmarks.md 2026-12-24 "pan-trained default": EPE 2.49 px at 1, 2.28 at 2, 2.25 at 6; each more costs ~10 ms a window, which 2 cores do not have
    input_scale: 0.2       # 640x480 -> 128x96, the embedded default's input size (what `auto` picks there)
    precision: fp32        # bf16 measured 1.8x SLOWER at this input size even on an AMX CPU (docs/benchmarks.md)
    backend: onnxruntime   # the network in ONNX Runtime: 0.65-0.71x torch eager at this size, same outputs to 3e-5 px
    num_threads: 1         # one torch thread: no over-subscription collapse when other processes share the cores
    scene_flow_stride: 2   # a 320x240 cloud (still 2.5x the model's 128x96 grid at this scale): 7.4 -> 1.8 MB per window
    # Set your camera's size and the model warms up at start, not on the first packet (640x480: max
    # latency 111-142 ms instead of 222-245 ms, the first window; docs/benchmarks.md):
    # sensor_width: 640
    # sensor_height: 480
