"""The package must be findable by `ros2 run lcb_ros <node>` after `pip install .` and colcon.

ros2run resolves a package through the ament index marker under a prefix in AMENT_PREFIX_PATH and
then looks for an executable file under PREFIX/lib/lcb_ros/. A wheel is what pip installs, so the
wheel's data files must hold exactly that layout, with the exec bit kept.
"""
import configparser
import stat
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NODE_EXECUTABLES = ("planner_node", "policy_node", "sim_bridge_node", "recorder_node")


@pytest.fixture(scope="module")
def wheel_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(REPO)],
        check=True, capture_output=True, text=True,
    )
    (path,) = out.glob("lcb_ros-*.whl")
    return path


@pytest.fixture(scope="module")
def wheel(wheel_path):
    with zipfile.ZipFile(wheel_path) as zf:
        return {info.filename: info for info in zf.infolist()}


def _data(wheel, suffix):
    return [name for name in wheel if ".data/data/" in name and name.endswith(suffix)]


def test_wheel_has_ament_index_marker_and_manifest(wheel):
    assert _data(wheel, "share/ament_index/resource_index/packages/lcb_ros")
    assert _data(wheel, "share/lcb_ros/package.xml")


@pytest.mark.parametrize("exe", NODE_EXECUTABLES)
def test_wheel_installs_executable_launcher_where_ros2_run_looks(wheel, exe):
    (name,) = _data(wheel, f"lib/lcb_ros/{exe}")
    mode = wheel[name].external_attr >> 16
    assert mode & stat.S_IXUSR, f"{name} lost its exec bit (mode {oct(mode)})"


def test_wheel_ships_launch_and_config(wheel):
    assert _data(wheel, "share/lcb_ros/launch/lcb.launch.py")
    assert _data(wheel, ".yaml"), "no YAML parameter files under share/lcb_ros/config"


def test_wheel_ships_the_recipes_lcb_train_recipe_finds_by_name(wheel):
    assert "lcb_ros/recipes/sort_planner_r27.json" in wheel


@pytest.mark.parametrize("exe", NODE_EXECUTABLES)
def test_launcher_runs_a_real_main(wheel_path, exe):
    """Each launcher imports `main` from a module that exists and defines it."""
    import importlib
    import re

    with zipfile.ZipFile(wheel_path) as zf:
        (name,) = [n for n in zf.namelist() if n.endswith(f".data/data/lib/lcb_ros/{exe}")]
        text = zf.read(name).decode()
    assert text.startswith("#!/usr/bin/env python3\n")
    module_name = re.search(r"^from ([\w.]+) import main$", text, re.M).group(1)
    assert callable(importlib.import_module(module_name).main)


def test_package_xml_declares_runtime_dependencies():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "lcb_ros"
    deps = {e.text for e in root.iter("exec_depend")}
    for needed in ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "diagnostic_msgs",
                   "rosgraph_msgs"):
        assert needed in deps, f"package.xml lacks <exec_depend>{needed}</exec_depend>"
    assert root.find("export/build_type").text == "ament_python"


def test_setup_cfg_sends_colcon_scripts_to_lib_package():
    cfg = configparser.ConfigParser()
    cfg.read(REPO / "setup.cfg")
    assert cfg["install"]["install_scripts"] == "$base/lib/lcb_ros"
    assert cfg["develop"]["script_dir"] == "$base/lib/lcb_ros"
    assert (REPO / "resource" / "lcb_ros").is_file()


def test_installed_prefix_resolves_like_ros2_run():
    """After `pip install .` (what .ci/setup does) the venv prefix is an ament prefix."""
    prefix = Path(sys.prefix)
    marker = prefix / "share/ament_index/resource_index/packages/lcb_ros"
    if not marker.exists():
        pytest.skip(f"lcb_ros is not installed non-editably in {prefix} (pip install -e drops data_files)")
    code = (
        "from ament_index_python.packages import get_package_prefix;"
        "print(get_package_prefix('lcb_ros'))"
    )
    env = {"AMENT_PREFIX_PATH": str(prefix), "PATH": "/usr/bin:/bin"}
    found = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           check=True).stdout.strip()
    assert Path(found) == prefix
    for exe in NODE_EXECUTABLES:
        path = prefix / "lib" / "lcb_ros" / exe
        assert path.is_file() and path.stat().st_mode & stat.S_IXUSR, f"{path} missing or not executable"
