"""The stream: event messages -> windows -> predictor -> outputs, with no rclpy.

The live node (`emotive_ros.node`), the offline bag processor (`emotive-bag process`) and the demo
all drive this package, so the same packets give the same outputs. It imports `emotive_core` (the
model) and `msg_adapters` (message <-> numpy); `emotive_ros` wires it to rclpy and rosbags.
"""
