"""The study's peer row (R0): LeRobot's own ACT, trained by `lerobot-train` on the study's LeRobot v3
export in LeRobot's venv, served in openpi's protocol (peers/lerobot_server.py) and evaluated by
`atomvla eval sim --policy server` on the same seeds as every other row.

    argv = lerobot_train_argv(peer, dataset, out_dir)     # the train/R0 step's command
    argv = resume_lerobot_train(argv)                     # continue from its last checkpoint
    with served(python, checkpoint) as uri: ...           # ws://127.0.0.1:PORT while it runs

The peer config (configs/study.yaml `peer:`): python (LeRobot's interpreter, default
.venv/lerobot/bin/python: `make lerobot-venv`), steps, batch_size, save_every, num_workers, seed,
device (cpu, or cuda on a GPU host) and options: more `lerobot-train` flags as {flag: value} (e.g.
policy.chunk_size: 10). ACT keeps LeRobot's defaults except what cannot run here: no ImageNet
backbone weights (torchvision would download them; our own backbone starts from random weights too).
The server evaluates on the CPU whatever device trained it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

REPO = Path(__file__).resolve().parents[3]
DEFAULT_PYTHON = ".venv/lerobot/bin/python"
PEERS = {"lerobot_act": "act"}  # study row `peer:` -> LeRobot policy type
PEER_KEYS = ("python", "steps", "batch_size", "save_every", "num_workers", "seed", "device", "options")
TRAIN_MODULE = "lerobot.scripts.lerobot_train"
LAST = Path("checkpoints") / "last" / "pretrained_model"  # lerobot-train's latest save in its output_dir


class PeerError(RuntimeError):
    """A peer that cannot be trained or served as asked; the message says why and what to do."""


def peer_python(peer: dict[str, Any]) -> str:
    py = Path(str(peer.get("python", DEFAULT_PYTHON)))
    py = py if py.is_absolute() else REPO / py
    if not py.is_file():
        raise PeerError(f"no LeRobot interpreter at {py}: run `make lerobot-venv` (LeRobot 0.4.4, ~8 GB)")
    return str(py)


def lerobot_train_argv(peer: dict[str, Any], kind: str, dataset: Path, out_dir: Path) -> list[str]:
    """`lerobot-train` of LeRobot policy `kind` on the LeRobot v3 dataset at `dataset` into `out_dir`."""
    if kind not in PEERS:
        raise PeerError(f"unknown peer {kind!r}; known: {sorted(PEERS)}")
    flags: dict[str, Any] = {
        "policy.type": PEERS[kind],
        "policy.device": peer.get("device", "cpu"),  # cuda on a GPU host (`--only train --rows R0` there)
        "policy.pretrained_backbone_weights": "null",
        "policy.push_to_hub": "false",
        "dataset.repo_id": "atomvla/study",
        "dataset.root": str(dataset),
        "dataset.video_backend": "pyav",  # torchcodec needs FFmpeg's shared libraries, pyav bundles them
        "batch_size": peer.get("batch_size", 32),
        "steps": peer.get("steps", 20000),
        "save_freq": peer.get("save_every", 500),
        "log_freq": 50,
        "num_workers": peer.get("num_workers", 2),
        "seed": peer.get("seed", 1000),
        "wandb.enable": "false",
        "output_dir": str(out_dir),
    }
    flags.update({str(k): v for k, v in (peer.get("options") or {}).items()})
    return [str(peer.get("python", DEFAULT_PYTHON)), "-m", TRAIN_MODULE, *(f"--{k}={v}" for k, v in flags.items())]


def is_lerobot_train(argv: list[str]) -> bool:
    return TRAIN_MODULE in argv


def resume_lerobot_train(argv: list[str]) -> list[str]:
    """The command that continues an interrupted `lerobot-train`: from its last checkpoint when it
    saved one (`--resume=true --config_path=...`); without one, the unfinished start's folder is
    removed (lerobot-train refuses an existing output_dir) and the training starts again."""
    out = Path(next(a.split("=", 1)[1] for a in argv if a.startswith("--output_dir=")))
    cfg = out / LAST / "train_config.json"
    py = str(Path(argv[0]) if Path(argv[0]).is_absolute() else REPO / argv[0])
    if cfg.is_file():
        return [py, "-m", TRAIN_MODULE, f"--config_path={cfg}", "--resume=true"]
    if out.exists():
        shutil.rmtree(out)
    return [py, *argv[1:]]


def checkpoint_of(out_dir: Path) -> Path:
    return out_dir / LAST


def training_record(checkpoint: Path) -> tuple[dict | None, str]:
    """(the training record of the dataset lerobot-train read, its robot_type), from the checkpoint's
    train_config.json dataset.root (data/provenance.py: the layout seeds `eval sim` refuses)."""
    from atomvla_core.data.lerobot import dataset_training_data

    cfg = Path(checkpoint) / "train_config.json"
    root = (json.loads(cfg.read_text()).get("dataset") or {}).get("root") if cfg.is_file() else None
    if not root or not (Path(root) / "meta" / "info.json").is_file():
        return None, "unknown"
    robot = json.loads((Path(root) / "meta" / "info.json").read_text()).get("robot_type") or "unknown"
    return dataset_training_data(root), str(robot)


@contextmanager
def served(python: str, checkpoint: Path, timeout_s: float = 600.0, log=None) -> Iterator[str]:
    """Serve `checkpoint` on 127.0.0.1 (a free port) with LeRobot's interpreter; yields its ws:// URI
    once it listens and stops it afterwards. Its output goes to `log` (a file object) or is dropped."""
    env = {
        **os.environ,
        "PYTHONPATH": str(REPO / "atomvla_core"),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "2"),
    }
    argv = [python, "-m", "atomvla_core.peers.lerobot_server", "--checkpoint", str(checkpoint), "--port", "0"]
    record, robot = training_record(checkpoint)
    tmp = tempfile.NamedTemporaryFile("w", suffix=".json", prefix="training_data_", delete=False)
    with tmp:
        json.dump(record, tmp)
    argv += ["--training-data", tmp.name, "--embodiment", robot]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True, bufsize=1)
    assert proc.stdout is not None
    found: dict[str, str] = {}
    lines: list[str] = []
    ready = threading.Event()

    def pump() -> None:  # read its output to the end: a full pipe would block the server
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if log is not None:
                log.write(line)
                log.flush()
            m = re.search(r"listening on (ws://\S+)", line)
            if m and not ready.is_set():
                found["uri"] = m.group(1)
                ready.set()
        ready.set()

    threading.Thread(target=pump, daemon=True).start()
    try:
        if not ready.wait(timeout_s) or "uri" not in found:
            tail = "".join(lines[-15:])
            raise PeerError(f"the LeRobot policy server did not start ({' '.join(argv)}):\n{tail}")
        yield found["uri"]
    finally:
        Path(tmp.name).unlink(missing_ok=True)
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def serve_and_eval(python: str, checkpoint: Path, eval_args: list[str]) -> int:
    """`atomvla eval sim EVAL_ARGS --policy server --server URI` against the served checkpoint."""
    if not (checkpoint / "config.json").is_file():
        raise PeerError(f"{checkpoint}: no config.json: has its lerobot-train finished a save?")
    with served(python, checkpoint, log=sys.stdout) as uri:
        argv = [
            sys.executable,
            "-m",
            "atomvla_core.cli",
            "eval",
            "sim",
            *eval_args,
            "--policy",
            "server",
            "--server",
            uri,
        ]
        return subprocess.run(argv).returncode
