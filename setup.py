"""ament_python package: `colcon build` installs executables to lib/dvrk_impedance/;
pip installs the same entry points as console scripts."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "dvrk_impedance"
HERE = Path(__file__).parent

# (ros2 run name, console script name, entry point)
EXECUTABLES = [
    ("describe", "dvrk-describe", "dvrk_impedance.model.summary:main"),
    ("record", "dvrk-record", "dvrk_impedance.ros.record:main"),
    ("replay", "dvrk-replay", "dvrk_impedance.ros.replay:main"),
    ("reindex", "dvrk-reindex", "dvrk_impedance.bags.reindex:main"),
    ("analyze", "dvrk-analyze", "dvrk_impedance.experiments.analyze:main"),
    ("sim", "dvrk-sim", "sim_bridge.sim_node:main"),
    ("controller", "dvrk-controller", "dvrk_impedance.ros.controller_node:main"),
    ("gains", "dvrk-gains", "dvrk_impedance.ros.gains:main"),
    ("run", "dvrk-run", "dvrk_impedance.experiments.runner:main"),
    ("render", "dvrk-render", "dvrk_impedance.viz.render:main"),
    ("sweep", "dvrk-sweep", "dvrk_impedance.experiments.sweep:main"),
    ("teleop", "dvrk-teleop", "dvrk_impedance.ros.teleop_node:main"),
    ("teleop_sim", "dvrk-teleop-sim", "dvrk_impedance.ros.teleop_sim:main"),
    ("identify", "dvrk-identify", "dvrk_impedance.calibration.cli:main"),
]


def config_files():
    """data_files entries mirroring config/ under share/<package>/config."""
    groups = {}
    for path in sorted((HERE / "config").rglob("*")):
        if path.is_file():
            rel = path.relative_to(HERE)
            groups.setdefault(str(Path("share", PACKAGE, rel.parent)), []).append(str(rel))
    return sorted(groups.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["dvrk_impedance*", "sim_bridge*", "ambf_client"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *config_files(),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dvrk_impedance developers",
    maintainer_email="dev@dvrk-impedance.invalid",
    description="Impedance control for the dVRK MTM and KUKA LBR, MuJoCo simulator, ADF loader",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            f"{name}={target}"
            for ros_name, script, target in EXECUTABLES
            for name in (ros_name, script)
        ],
    },
)
