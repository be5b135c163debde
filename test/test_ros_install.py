"""The README's "On a ROS 2 install" recipe, as far as this machine allows, and the package metadata.

Simulated: no apt ROS here, so the shared venv stands in for `/opt/ros/jazzy` plus the
`--system-site-packages` venv; colcon comes from PyPI. `colcon build` runs in a temporary
workspace and the installed entry point (what `ros2 run emotive_ros emotive_node` executes)
runs in a clean environment (`env -i`).
"""

from __future__ import annotations

import ast
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
PACKAGE_FILES = (
    "setup.py",
    "setup.cfg",
    "package.xml",
    "resource",
    "config",
    "launch",
    "emotive_core",
    "emotive_stream",
    "emotive_ros",
    "msg_adapters",
)

#: top-level module -> the package.xml key that provides it (rosdep names)
ROSDEP_KEYS = {
    "rclpy": "rclpy",
    "rcl_interfaces": "rcl_interfaces",
    "builtin_interfaces": "builtin_interfaces",
    "std_msgs": "std_msgs",
    "sensor_msgs": "sensor_msgs",
    "diagnostic_msgs": "diagnostic_msgs",
    "event_camera_msgs": "event_camera_msgs",
    "rosgraph_msgs": "rclpy",  # rclpy's own dependency (/clock of the player)
    "ament_index_python": "ament_index_python",
    "launch": "launch",
    "launch_ros": "launch_ros",
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "numba": "python3-numba",
    "matplotlib": "python3-matplotlib",
    "PIL": "python3-pil",
    "tqdm": "python3-tqdm",
    "h5py": "python3-h5py",
    "torch": "pip:torch",
    "onnxruntime": "pip:onnxruntime",
    "onnx": "pip:onnx",
}
#: optional event packages (imported only when a topic has that type; comment in package.xml)
OPTIONAL = {"dvs_msgs", "event_array_msgs", "prophesee_event_msgs"}


def _readme_section() -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index("## On a ROS 2 install")
    end = text.index("\n## ", start + 3)
    return text[start:end]


def _declared() -> set[str]:
    root = ET.parse(ROOT / "package.xml").getroot()
    keys = {e.text for e in root if e.tag in ("depend", "exec_depend") and e.text}
    # pip-only packages: named in package.xml's "pip only" comment (and in setup.py)
    comment = re.search(r"pip only \(no rosdep key\):(.*?)-->", (ROOT / "package.xml").read_text(), re.S)
    assert comment, "package.xml has no 'pip only (no rosdep key):' comment"
    names = re.findall(r"[A-Za-z][\w-]*", re.sub(r"\([^)]*\)", "", comment.group(1)))
    return keys | {f"pip:{n}" for n in names}


def test_package_xml_declares_every_import_of_the_node() -> None:
    """Every third-party module imported (anywhere, lazily too) by a module that a running node
    has loaded, and by the launch file, is declared in package.xml; rosbags and flow_vis are not
    among them."""
    probe = (
        "import sys, json\n"
        "import emotive_ros.node_cli, emotive_ros.node\n"
        "from emotive_stream.predictors import load_predictor, MeanDisplacementPredictor\n"
        "from msg_adapters import images, pointcloud, events\n"
        "import numpy as np\n"
        "images.flow_bgr8_msg(np.zeros((2, 4, 4), np.float32), 0, 'a')\n"
        "images.motion_in_depth_bgr8_msg(np.ones((4, 4), np.float32), 0, 'a')\n"
        "load_predictor('', 'cpu')\n"
        "print(json.dumps(sorted(m.__file__ for m in list(sys.modules.values()) "
        "if getattr(m, '__file__', None))))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    import json

    files = [Path(f) for f in json.loads(r.stdout.splitlines()[-1])]
    own_tops = {"emotive_core", "emotive_stream", "emotive_ros", "msg_adapters"}
    # the package's own modules (a venv inside the checkout holds third-party ones)
    own = [f for f in files if any(ROOT / t in f.parents for t in own_tops) and f.suffix == ".py"]
    assert any(f.name == "node.py" for f in own)
    own.append(ROOT / "launch" / "emotive.launch.py")
    loaded = {f.relative_to(ROOT).with_suffix("").as_posix().replace("/", ".") for f in own}
    assert "msg_adapters.typestore" not in loaded and "msg_adapters.bags" not in loaded
    used: dict[str, str] = {}
    for f in own:
        for node in ast.walk(ast.parse(f.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for n in names:
                top = n.split(".")[0]
                if top not in sys.stdlib_module_names and top not in own_tops and top != "__future__":
                    used.setdefault(top, f.name)
    assert "rosbags" not in used and "flow_vis" not in used, used
    declared = _declared()
    undeclared = {m: f for m, f in used.items() if m not in OPTIONAL and ROSDEP_KEYS.get(m) not in declared}
    assert not undeclared, f"imports not declared in package.xml: {undeclared}"


def test_setup_py_lists_pip_dependencies_and_is_not_zip_safe() -> None:
    tree = ast.parse((ROOT / "setup.py").read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup")
    kw = {k.arg: k.value for k in call.keywords}
    requires = ast.literal_eval(kw["install_requires"])
    for name in ("numpy", "scipy", "torch", "pyyaml", "numba", "matplotlib", "pillow", "rosbags"):
        assert name in requires
    assert "flow-vis" not in requires and "flow_vis" not in requires
    assert "zip_safe" not in kw or ast.literal_eval(kw["zip_safe"]) is False


def test_launch_file_exposes_every_parameter_and_scopes_discovery(monkeypatch: pytest.MonkeyPatch) -> None:
    """`launch` is not on PyPI: load the launch file against recording stand-ins of its classes
    and check what it declares (every parameter, namespace) and that the discovery range goes
    to the node's own environment (no SetEnvironmentVariable for the whole launch)."""
    import types

    made: dict[str, list] = {"args": [], "nodes": []}

    class Rec:
        def __init__(self, *a: object, **k: object) -> None:
            self.a, self.k = a, k

    class Arg(Rec):
        def __init__(self, name: str, **k: object) -> None:
            super().__init__(name, **k)
            made["args"].append((name, k))

    class NodeRec(Rec):
        def __init__(self, **k: object) -> None:
            super().__init__(**k)
            made["nodes"].append(k)

    class Context:
        launch_configurations = {"window_ms": "20", "camera_info_topic": "", "input_scale": "0.5"}

    mods = {
        "launch": types.ModuleType("launch"),
        "launch.actions": types.ModuleType("launch.actions"),
        "launch.substitutions": types.ModuleType("launch.substitutions"),
        "launch_ros": types.ModuleType("launch_ros"),
        "launch_ros.actions": types.ModuleType("launch_ros.actions"),
    }
    mods["launch"].LaunchDescription = Rec
    mods["launch"].LaunchContext = Context
    mods["launch.actions"].DeclareLaunchArgument = Arg
    mods["launch.actions"].OpaqueFunction = Rec
    mods["launch.substitutions"].LaunchConfiguration = lambda name: f"$({name})"
    mods["launch_ros.actions"].Node = NodeRec
    for k, v in mods.items():
        monkeypatch.setitem(sys.modules, k, v)
    monkeypatch.setattr("ament_index_python.packages.get_package_share_directory", lambda p: str(ROOT))
    import importlib.util

    spec = importlib.util.spec_from_file_location("emotive_launch", ROOT / "launch" / "emotive.launch.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    desc = mod.generate_launch_description()
    from emotive_stream.settings import for_front_end

    PARAMETERS = for_front_end("node")

    names = {n for n, _ in made["args"]}
    assert {p.name for p in PARAMETERS} | {"namespace", "params_file", "discovery_range"} <= names
    assert "SetEnvironmentVariable" not in (ROOT / "launch" / "emotive.launch.py").read_text()
    (opaque,) = [a for a in desc.a[0] if isinstance(a, Rec) and "function" in a.k]
    (node,) = opaque.k["function"](Context())
    assert node.k["namespace"] == "$(namespace)"
    assert node.k["additional_env"] == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "$(discovery_range)"}
    # only the arguments given override the params file, typed like the parameter table
    assert node.k["parameters"][1] == {"window_ms": 20, "camera_info_topic": "", "input_scale": 0.5}


def _clean_env_run(script: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    """bash `script` in `env -i` with only HOME/PATH: the venv (our stand-in for /opt/ros/jazzy +
    the system-site-packages venv) is activated by the script itself."""
    return subprocess.run(
        ["bash", "-c", script], cwd=cwd, env=_clean_env(), capture_output=True, text=True, timeout=timeout
    )


def _clean_env(**extra: str) -> dict[str, str]:
    """HOME and PATH only, plus the loopback-only DDS profile (no traffic leaves 127.0.0.1)."""
    from emotive_ros.dds import loopback_env

    base = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/bin:/bin", **extra}
    return loopback_env(base, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))


@pytest.mark.skipif(
    not (VENV_BIN / "colcon").exists(), reason="colcon (PyPI colcon-core, colcon-ros) not installed"
)
def test_colcon_build_and_the_installed_node_in_a_clean_environment(tmp_path: Path) -> None:
    section = _readme_section()
    build = 'python "$(command -v colcon)" build --packages-select emotive_ros'
    for cmd in (build, "source install/setup.bash", "emotive_node --help"):
        assert cmd in section, cmd  # the commands run here are the README's
    ws = tmp_path / "ws"
    src = ws / "src" / "emotive_ros"
    src.mkdir(parents=True)
    for name in PACKAGE_FILES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(p, src / name)
    activate = f"source {VENV_BIN / 'activate'}"
    r = _clean_env_run(f"set -e; {activate}; {build}", ws, 300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    installed = ws / "install" / "emotive_ros"
    assert (installed / "share" / "emotive_ros" / "package.xml").is_file()
    assert (installed / "share" / "emotive_ros" / "config" / "emotive_node.yaml").is_file()
    assert (installed / "share" / "emotive_ros" / "launch" / "emotive.launch.py").is_file()
    assert (installed / "share" / "ament_index" / "resource_index" / "packages" / "emotive_ros").is_file()
    exe = installed / "lib" / "emotive_ros" / "emotive_node"  # what `ros2 run` executes
    assert os.access(exe, os.X_OK)

    r = _clean_env_run(
        f"set -e; {activate}; source install/setup.bash; emotive_node --help; "
        "python -c 'import emotive_ros, emotive_core as c; print(emotive_ros.__file__); print(c.__file__)'",
        ws,
        120,
    )
    assert r.returncode == 0, r.stderr
    assert "input_scale" in r.stdout and "scene_flow_stride" in r.stdout
    assert str(installed) in r.stdout.splitlines()[-1] and str(installed) in r.stdout.splitlines()[-2]

    # the installed node itself: installed weights and params file, then Ctrl-C -> exit 0
    params = installed / "share" / "emotive_ros" / "config" / "emotive_node.yaml"
    log = tmp_path / "node.log"
    env = _clean_env(OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [
                "bash",
                "-c",
                f"{activate}; source install/setup.bash; exec {exe} --ros-args -r __ns:=/cam0 "
                f"--params-file {params} -p device:=cpu",
            ],
            cwd=ws,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        deadline = time.monotonic() + 120
        while "DEPTH-NORMALISED" not in log.read_text():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = log.read_text()
    assert rc == 0 and "Traceback" not in text, text
    assert f"model weights: {installed}" in text, text  # the installed default.pt, not the source tree's
