"""atomvla_core: an ament_python package that is also pip-installable (pip install -e atomvla_core)."""

from setuptools import find_packages, setup

PACKAGE = "atomvla_core"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    package_data={PACKAGE: ["**/*.json", "**/*.yaml", "**/*.txt", "**/*.md"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    python_requires=">=3.11",
    zip_safe=False,
    entry_points={"console_scripts": ["atomvla = atomvla_core.cli:main"]},
)
