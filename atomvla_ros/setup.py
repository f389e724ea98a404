"""atomvla_ros: ament_python package; `ros2 run atomvla_ros <node>` finds lib/atomvla_ros/<node>."""

from pathlib import Path

from setuptools import setup

PACKAGE = "atomvla_ros"
HERE = Path(__file__).parent
# Every module named *_node.py is a node with a main(); one executable each.
NODES = sorted(p.stem for p in (HERE / PACKAGE).glob("*_node.py"))
# + tools that are not nodes (atomvla_ros/tools): `ros2 run atomvla_ros preflight` checks the robot before a run
TOOLS = {"preflight": f"{PACKAGE}.tools.preflight:main"}


def _files(sub: str) -> list[str]:
    return sorted(str(p.relative_to(HERE)) for p in (HERE / sub).glob("*") if p.is_file())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE, f"{PACKAGE}.tools", f"{PACKAGE}.tools.cli"],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", _files("launch")),
        (f"share/{PACKAGE}/config", _files("config")),
    ],
    python_requires=">=3.11",
    zip_safe=False,
    entry_points={
        "console_scripts": [f"{n} = {PACKAGE}.{n}:main" for n in NODES] + [f"{n} = {t}" for n, t in TOOLS.items()],
        # the ROS command groups of `atomvla` (run, eval ros, bag play, record, teleop, viz): atomvla_core/cli/plugins.py
        "atomvla.cli": ["ros = atomvla_ros.tools.cli:register"],
    },
)
