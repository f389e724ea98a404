"""robot_description: URDF/MJCF/limits installed to share/ for ROS, paths importable from Python."""

from pathlib import Path

from setuptools import setup

PACKAGE = "robot_description"
HERE = Path(__file__).parent


def _files(sub: str) -> list[str]:
    return sorted(str(p.relative_to(HERE)) for p in (HERE / sub).glob("*") if p.is_file())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", [f for f in ("package.xml", "README.md") if (HERE / f).is_file()]),
        (f"share/{PACKAGE}/urdf", _files("urdf")),
        (f"share/{PACKAGE}/mjcf", _files("mjcf")),
        (f"share/{PACKAGE}/config", _files("config")),
    ],
    python_requires=">=3.11",
    zip_safe=False,
)
