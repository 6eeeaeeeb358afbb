"""ament_python package: `colcon build` installs executables to lib/dvrk_impedance/;
pip installs the same entry points as console scripts. Both build the compiled per-period
core (compiled/, the extension dvrk_impedance._compiled) against the Pinocchio C++ library
and headers of the `pin` wheel (its cmeel prefix), Eigen's headers from `cmeel-eigen` and
pybind11: setuptools, because colcon builds an ament_python package through this file."""

import os
import sys
from pathlib import Path

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext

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
    ("pedal", "dvrk-pedal", "dvrk_impedance.ros.pedal:main"),
]


def compiled_extension() -> Extension:
    """The C++ core. Stops the build, naming what is missing, when a prerequisite is absent:
    there is no fallback to the Python reference."""
    missing = []
    try:
        import pybind11
    except ImportError:
        missing.append("pybind11")
    prefixes = [Path(p) / "cmeel.prefix" for p in sys.path]
    prefix = next((p for p in prefixes if (p / "include" / "pinocchio").is_dir()), None)
    if prefix is None:
        missing.append("pin (Pinocchio's C++ headers under cmeel.prefix/include/pinocchio)")
    elif not (prefix / "include" / "eigen3" / "Eigen").is_dir():
        missing.append("cmeel-eigen (Eigen's headers under cmeel.prefix/include/eigen3)")
    mujoco_dirs = [Path(p) / "mujoco" for p in sys.path]
    mujoco_dir = next((p for p in mujoco_dirs if (p / "include" / "mujoco").is_dir()), None)
    libmujoco = sorted(mujoco_dir.glob("libmujoco.so.*")) if mujoco_dir else []
    if not libmujoco:
        missing.append("mujoco (its C API: mujoco/include/mujoco and libmujoco.so.<version>)")
    if missing:
        sys.exit(
            "dvrk_impedance: cannot build the compiled core (compiled/): missing "
            + ", ".join(missing)
            + ". Install the pinned set first: pip install -r requirements.lock"
        )
    sources = sorted(str(p.relative_to(HERE)) for p in (HERE / "compiled" / "src").glob("*.cpp"))
    headers = sorted(str(p.relative_to(HERE)) for p in (HERE / "compiled").rglob("*.hpp"))
    lib = str(prefix / "lib")
    return Extension(
        f"{PACKAGE}._compiled",
        sources=sources,
        depends=headers,
        include_dirs=["compiled/include"],
        # What Pinocchio's CMake config exports (FACTS: without them its joint variant fails).
        define_macros=[
            ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
            ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
            ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
            ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
            ("PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", None),
        ],
        library_dirs=[lib],
        libraries=["pinocchio_default"],
        # MuJoCo's library by its file name (the wheel has no libmujoco.so link).
        extra_objects=[str(libmujoco[-1])],
        runtime_library_dirs=[lib, str(mujoco_dir)],
        # Third-party headers as system headers: -Wall -Wextra speak of our code only.
        extra_compile_args=[
            "-std=c++17",
            "-O3",
            "-DNDEBUG",
            "-g0",
            "-Wall",
            "-Wextra",
            "-fvisibility=hidden",
        ]
        + [
            f"-isystem{p}"
            for p in (
                pybind11.get_include(),
                prefix / "include",
                prefix / "include" / "eigen3",
                mujoco_dir / "include",
            )
        ],
        language="c++",
    )


def _core_headers(path: Path, seen: set) -> set:
    """The core's headers a source includes, directly or through another of them."""
    for line in path.read_text().splitlines():
        if line.startswith('#include "dvrk/'):
            header = HERE / "compiled" / "include" / line.split('"')[1]
            if header not in seen:
                seen.add(header)
                _core_headers(header, seen)
    return seen


def _needs_recompile(obj: str, src: str) -> bool:
    """An object is rebuilt when it is older than its source or a core header it includes
    (Pinocchio's translation unit, the slow one, only when the robot terms change)."""
    if not os.path.exists(obj):
        return True
    built = os.path.getmtime(obj)
    inputs = [Path(src), *_core_headers(Path(src), set())]
    return any(os.path.getmtime(p) > built for p in inputs)


def parallel_compile():
    """Compile the core's translation units side by side (one per core), each only when it
    or a header changed."""
    try:
        from pybind11.setup_helpers import ParallelCompile
    except ImportError:
        return
    ParallelCompile(default=os.cpu_count() or 1, needs_recompile=_needs_recompile).install()


class BuildExt(build_ext):
    """build_ext, whose object files go to $DVRK_COMPILED_OBJECTS when set: a build out of
    the tree (colcon's) then reuses the objects an in-place build left there, compiling only
    what is older than its sources (the same check as always), and links."""

    def finalize_options(self):
        super().finalize_options()
        objects = os.environ.get("DVRK_COMPILED_OBJECTS")
        if objects:
            self.build_temp = objects


def config_files():
    """data_files entries mirroring config/ under share/<package>/config."""
    groups = {}
    for path in sorted((HERE / "config").rglob("*")):
        if path.is_file():
            rel = path.relative_to(HERE)
            groups.setdefault(str(Path("share", PACKAGE, rel.parent)), []).append(str(rel))
    return sorted(groups.items())


parallel_compile()
setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["dvrk_impedance*", "sim_bridge*", "ambf_client"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *config_files(),
    ],
    # ./dev installs the package (editable) with DVRK_COMPILED_INPLACE=1 and then builds the
    # core in place itself, incrementally; every other install builds it here.
    ext_modules=[] if os.environ.get("DVRK_COMPILED_INPLACE") == "1" else [compiled_extension()],
    cmdclass={"build_ext": BuildExt},
    install_requires=["setuptools"],
    zip_safe=False,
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
