"""The package installs the ROS 2 way: colcon build puts every executable where `ros2 run`
looks (lib/<package>/), with the ament marker, package.xml and config/ in share/."""

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "dvrk_impedance"


def executables():
    """(ros2 run name, console script, entry point) from setup.py's EXECUTABLES table."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    node = next(
        n for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "EXECUTABLES"
    )
    return ast.literal_eval(node.value)


def test_package_xml_is_valid_format_3():
    pkg = parse_package(str(ROOT / "package.xml"))
    pkg.validate()
    assert pkg.package_format == 3 and pkg.name == PACKAGE
    assert pkg.get_build_type() == "ament_python"
    exec_deps = {d.name for d in pkg.exec_depends}
    assert {
        "rclpy",
        "sensor_msgs",
        "geometry_msgs",
        "std_msgs",
        "std_srvs",
        "rosgraph_msgs",
    } <= exec_deps


def test_colcon_build_installs_executables_for_ros2_run(tmp_path):
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent)) or shutil.which("colcon")
    assert colcon, "colcon-core is part of the pinned environment"
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}:{os.environ['PATH']}")
    # The core's objects from ./dev's in-place build are reused (only what is out of date is
    # compiled): this checks what colcon installs; ./dev and test_compiled check the build.
    objects = sorted((ROOT / "build").glob("temp.*/compiled/src"))
    if objects:
        env["DVRK_COMPILED_OBJECTS"] = str(objects[-1].parents[1])
    subprocess.run(
        [colcon, "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(ROOT),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
        check=True, env=env, capture_output=True, timeout=300,
    )  # fmt: skip
    prefix = tmp_path / "install" / PACKAGE
    lib = prefix / "lib" / PACKAGE
    for ros_name, script, _ in executables():
        for name in (ros_name, script):
            assert (lib / name).is_file() and os.access(lib / name, os.X_OK), name
    site = next((prefix / "lib").glob("python3*/site-packages"))
    assert list((site / PACKAGE).glob("_compiled*.so")), "the compiled core is installed"
    share = prefix / "share"
    assert (share / "ament_index/resource_index/packages" / PACKAGE).is_file()
    assert (share / PACKAGE / "package.xml").is_file()
    assert (share / PACKAGE / "config/robots/mtm.yaml").is_file()
    # `ros2 run dvrk_impedance describe kuka` from the install, finding config/ through ament.
    run_env = dict(env, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    out = subprocess.run(
        [str(lib / "describe"), "kuka"],
        cwd=tmp_path,
        env=run_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert str(share / PACKAGE / "config/robots/kuka_lbr.yaml") in out.stdout
