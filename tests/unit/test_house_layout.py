"""The layout rules of the house (issue 24), checked on the source tree so a change that breaks one
fails here: no import cycle between modules, atomvla_core never imports atomvla_ros or rclpy (not
even inside a function), the node folder holds nodes and what only nodes use, the CLI is thin
modules, the seed ranges are defined once, and `atomvla` works where ROS is not installed."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CORE = REPO / "atomvla_core" / "atomvla_core"
ROS = REPO / "atomvla_ros" / "atomvla_ros"
ROS_MODULES = ("atomvla_ros", "rclpy", "rosidl_runtime_py", "rosgraph_msgs", "std_msgs", "sensor_msgs")
ROS_MODULES += ("trajectory_msgs", "diagnostic_msgs", "geometry_msgs", "std_srvs", "builtin_interfaces")


def module_graph(pkg_dir: Path) -> dict[str, set[str]]:
    """{module: modules of the same package it imports} from every import statement, those inside
    functions and `if TYPE_CHECKING:` included (a lazy import is still a dependency). An import of
    a package's own parent is not counted (Python imports parents first anyway)."""
    mods: dict[str, tuple[Path, bool]] = {}
    for p in pkg_dir.rglob("*.py"):
        parts = list(p.relative_to(pkg_dir.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)

    def known(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, (path, is_pkg) in mods.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                names = [target] + [f"{target}.{a.name}" for a in node.names]
            for n in names:
                k = known(n)
                if k and k != mod and not mod.startswith(k + "."):
                    deps.add(k)
        graph[mod] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def imported_names(path: Path) -> set[str]:
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            found.add(node.module)
    return found


def test_the_cycle_finder_finds_a_lazy_and_a_type_only_cycle(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import x\n")
    (pkg / "b.py").write_text("def f():\n    from .a import y\n")  # lazy: still a loop
    (pkg / "sub" / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..d import T\n")
    (pkg / "d.py").write_text("from pkg.sub import c\n")
    (pkg / "e.py").write_text("from . import a\n")  # depends on the loop, is not in it
    assert sorted(cycles(module_graph(pkg))) == [["pkg.a", "pkg.b"], ["pkg.d", "pkg.sub.c"]]


@pytest.mark.parametrize("pkg", [CORE, ROS], ids=["atomvla_core", "atomvla_ros"])
def test_no_import_cycle_between_modules(pkg):
    found = cycles(module_graph(pkg))
    assert not found, f"import cycles (give each pair one direction): {found}"


def test_core_never_imports_ros():
    offenders = {
        str(p.relative_to(REPO)): sorted(n for n in imported_names(p) if n.split(".")[0] in ROS_MODULES)
        for p in CORE.rglob("*.py")
    }
    offenders = {k: v for k, v in offenders.items() if v}
    assert not offenders, f"atomvla_core imports ROS (move it to atomvla_ros): {offenders}"


# What the node folder may hold beside *_node.py: what only nodes use.
NODE_HELPERS = {"__init__", "topics", "params", "conversions", "node_main", "latest_reader"}


def test_node_folder_holds_nodes_and_their_helpers_only():
    stems = {p.stem for p in ROS.glob("*.py")}
    nodes = {s for s in stems if s.endswith("_node")}
    assert {"sim_robot_node", "camera_node", "policy_node", "streamer_node", "subtask_monitor_node"} <= nodes
    assert stems - nodes - NODE_HELPERS == set(), "tools belong in atomvla_ros/tools/"
    # the helpers are used by nodes: a helper no node imports is a tool in the wrong room
    node_imports = set().union(*(imported_names(ROS / f"{n}.py") for n in nodes))
    node_imports |= {f"atomvla_ros.{m}" for n in nodes for m in _relative_imports(ROS / f"{n}.py")}
    unused = {h for h in NODE_HELPERS - {"__init__"} if f"atomvla_ros.{h}" not in node_imports}
    assert not unused, f"helpers no node uses (move them to tools/): {unused}"


def _relative_imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            out |= {node.module} if node.module else {a.name for a in node.names}
    return out


@pytest.mark.parametrize("folder", [CORE / "cli", ROS / "tools" / "cli"], ids=["core", "ros"])
def test_cli_modules_are_thin(folder):
    sizes = {p.name: len(p.read_text().splitlines()) for p in folder.glob("*.py")}
    assert len(sizes) >= 5
    assert max(sizes.values()) <= 300, f"CLI modules over 300 lines: {sizes}"


def test_seed_ranges_are_defined_once():
    """The held-out boundary and the split ranges are assigned in atomvla_core/seeds.py only."""
    names = {"HELD_OUT_SEED", "TRAIN_SEEDS", "DEV_SEEDS", "TEST_SEEDS"}
    where = []
    for p in [*REPO.glob("atomvla_*/**/*.py"), *REPO.glob("scripts/*.py"), *REPO.glob("benchmarks/*.py")]:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.Assign, ast.AnnAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                if any(isinstance(t, ast.Name) and t.id in names for t in targets):
                    where.append(str(p.relative_to(REPO)))
    assert where and set(where) == {"atomvla_core/atomvla_core/seeds.py"}, where
    # the rebuild script checks its demo seeds against the range it reads from there
    assert "-m atomvla_core.seeds train" in (REPO / "scripts/train_demo_checkpoint.sh").read_text()


# Run `atomvla` in a fresh interpreter in which the blocked packages (atomvla_ros, ROS) fail to import.
_WITHOUT_ROS = """
import sys
for name in {blocked!r}:  # None in sys.modules: `import name` fails, importlib.util.find_spec says absent
    sys.modules[name] = None
sys.argv = ["atomvla", *{argv!r}]
from atomvla_core.cli import main
main()
"""


def _atomvla_without_ros(*argv: str, blocked: tuple[str, ...] = ROS_MODULES) -> subprocess.CompletedProcess:
    code = _WITHOUT_ROS.format(blocked=blocked, argv=list(argv))
    env = {**os.environ, "COLUMNS": "200", "ATOMVLA_NO_NETNS": "1"}  # no re-exec: the block must hold
    return subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, timeout=120, env=env)


@pytest.mark.parametrize(
    "blocked", [ROS_MODULES, tuple(m for m in ROS_MODULES if m != "atomvla_ros")], ids=["no-atomvla_ros", "no-rclpy"]
)
def test_atomvla_works_without_ros_and_names_what_is_missing(blocked):
    r = _atomvla_without_ros("train", "sft", "--help", blocked=blocked)
    assert r.returncode == 0, r.stderr
    assert "--dataset" in r.stdout and "Supervised flow-matching" in r.stdout
    r = _atomvla_without_ros("--help", blocked=blocked)
    assert r.returncode == 0 and "record" in r.stdout and "train" in r.stdout, r.stdout + r.stderr
    for argv in (
        ["record", "--out", "x", "--instruction", "y"],
        ["run", "sim"],
        ["eval", "ros", "--episodes", "1", "--out", "x"],
    ):
        r = _atomvla_without_ros(*argv, blocked=blocked)
        assert r.returncode == 2, (argv, r.stdout, r.stderr)
        assert "needs the ROS 2 runtime" in r.stderr and "atomvla_ros" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr


def test_the_ros_plugin_registers_every_ros_command():
    from atomvla_core.cli import GROUPS, app
    from atomvla_core.cli.plugins import ROS_COMMANDS, names
    from atomvla_core.cli.root import plugin_errors

    assert plugin_errors() == {}
    for group, name in ROS_COMMANDS:
        target = GROUPS[group] if group else app
        cmd = next((c for c in target.registered_commands if c.name == name), None)
        if cmd is not None:  # a real command, not the stand-in
            assert cmd.callback is not None and cmd.callback.__module__.startswith("atomvla_ros.tools.cli"), name
        else:
            assert name in names(target)


# Packages of the sim, training and dev sets (requirements/) that the robot computer does not have.
NOT_ON_THE_ROBOT = ("mujoco", "matplotlib", "pyarrow", "av", "rosbags", "pytest", "hypothesis", "colcon_core")
_ROBOT_NODES = """
import sys
for name in {blocked!r}:  # None in sys.modules: `import name` fails, importlib.util.find_spec says absent
    sys.modules[name] = None
import importlib
for m in ("camera_node", "policy_node", "streamer_node", "subtask_monitor_node", "recorder_node", "viz_node",
          "tools.launcher", "tools.preflight", "tools.record", "tools.teleop", "tools.healthcheck"):
    importlib.import_module("atomvla_ros." + m)
import numpy as np
from atomvla_core.model.checkpoint import load_policy
from atomvla_core.paths import demo_checkpoint
policy = load_policy(demo_checkpoint())
cams = policy.config.backbone.cameras
h, w = policy.config.backbone.image_size
chunk = policy.predict_chunk({{c: np.zeros((h, w, 3), np.uint8) for c in cams}}, np.zeros(14), "put the red cube into the bowl", "Pick up the red cube", seed=0)
from atomvla_core.subtasks.progress import SubtaskProgressTracker
print("ok", np.asarray(chunk).shape)
"""


def test_the_robot_nodes_and_the_policy_run_on_the_runtime_set():
    """What docker/robot.Dockerfile installs (requirements/runtime.txt) is enough for the robot's
    nodes and for one inference of the demo checkpoint: no MuJoCo, plots, datasets or test tools."""
    code = _ROBOT_NODES.format(blocked=NOT_ON_THE_ROBOT)
    r = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().startswith("ok (10, 14)"), r.stdout


def _exec_depends(package_xml: Path) -> set[str]:
    import xml.etree.ElementTree as ET

    root = ET.parse(package_xml).getroot()
    return {e.text.strip() for e in root.iter() if e.tag in ("exec_depend", "depend") and e.text}


def test_package_xml_tells_the_truth_about_ros_dependencies():
    """atomvla_core declares no ROS package; atomvla_ros declares every ROS package it imports."""
    core = _exec_depends(CORE.parent / "package.xml")
    assert "rclpy" not in core and not {d for d in core if d.endswith("_msgs") or d.endswith("_srvs")}
    ros_deps = _exec_depends(ROS.parent / "package.xml")
    used = {n.split(".")[0] for p in ROS.rglob("*.py") for n in imported_names(p)}
    used = {u for u in used if u in ROS_MODULES and u not in ("atomvla_ros", "rosidl_runtime_py")}
    assert used, "atomvla_ros imports no ROS package?"
    assert used <= ros_deps, f"imported but not in atomvla_ros/package.xml: {sorted(used - ros_deps)}"
    assert {"atomvla_core", "robot_description"} <= ros_deps
