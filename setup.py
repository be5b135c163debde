"""ament_python package: `colcon build` on a real ROS install, `pip install -e .` here."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "emotive_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["emotive_core*", "msg_adapters*", "emotive_stream*", "emotive_ros*"]),
    package_data={
        "emotive_core": ["configs/*.yaml", "weights/*.pt", "weights/*.md", "weights/*.sha256"],
        "msg_adapters": ["msg_defs/*/msg/*.msg"],
        "emotive_ros": ["fastdds_loopback.xml"],
    },
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
    ],
    # pip names of the runtime dependencies (versions: constraints.txt); ROS packages come from
    # package.xml / rosdep, not pip
    install_requires=[
        "setuptools",
        "numpy",
        "scipy",
        "torch",
        "onnxruntime",  # setting backend: onnxruntime
        "onnx",  # its export
        "pyyaml",
        "numba",
        "matplotlib",
        "pillow",
        "tqdm",
        "h5py",
        "hdf5plugin",
        "rosbags",
        "mcap",
        "mcap-ros2-support",
        "dv-processing",  # AEDAT 4 recordings (emotive-bag convert events)
        "faery",  # Event Stream .es recordings
    ],
    zip_safe=False,  # the weights and configs are read as files
    maintainer="emotive_ros developers",
    maintainer_email="emotive-ros@users.noreply.github.com",
    description="EMoTive (ICCV 2025) event-based optical flow, motion in depth and scene flow for ROS 2.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "emotive_node = emotive_ros.node_cli:main",
            "emotive-node = emotive_ros.node_cli:main",
            "emotive-bag = emotive_ros.bag_tool:main",
            "emotive-demo = emotive_ros.demo:main",
            "emotive-model = emotive_core.model.cli:main",
            "emotive-generate = emotive_core.data.generate:main",
            "emotive-train = emotive_core.train:main",
            "emotive-eval = emotive_core.evaluate:main",
            "emotive-adapt = emotive_core.unsupervised.adapt:main",
        ],
    },
)
