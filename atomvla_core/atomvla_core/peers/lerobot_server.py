"""A LeRobot policy checkpoint served in openpi's protocol (atomvla_core.serve), for `atomvla eval sim
--policy server --server ws://127.0.0.1:PORT` (issue 27's R0: LeRobot's own ACT, trained with
LeRobot's trainer on the study's LeRobot v3 export, scored in our closed loop).

Runs in LeRobot's venv (`make lerobot-venv` builds .venv/lerobot: LeRobot 0.4.4 and its torch 2.10,
apart from ours), with atomvla_core on PYTHONPATH: it imports only atomvla_core.serve (numpy,
msgpack, websockets), never the rest of our stack.

    PYTHONPATH=atomvla_core .venv/lerobot/bin/python -m atomvla_core.peers.lerobot_server \\
        --checkpoint runs/study/rows/R0/checkpoints/last/pretrained_model [--port 8000]

What the policy is given: each camera's image, resized (area) to the size it trained on when the
client renders another (the study's evaluation renders 640x360, its demos were 320x180), the 14-D
state and the instruction as LeRobot's `task`. What it answers: its whole predicted chunk
(`chunk_size` x 14, unnormalised by its own post-processor); the harness's scheduler decides how much
of it runs before the next inference, as for every row. The metadata carries the training record
it is given (--training-data: the layout seeds of its dataset's episodes), so `eval sim` refuses
its training layouts as it does ours.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np

IMAGE_FEATURE = "observation.images."
STATE_FEATURE = "observation.state"


class LeRobotChunkPolicy:
    """A LeRobot checkpoint as atomvla_core.serve's ChunkPolicy: predict_chunk(images, state, instruction)."""

    def __init__(self, checkpoint: str | Path, device: str = "cpu") -> None:
        import torch
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        self.torch = torch
        self.checkpoint = Path(checkpoint)
        if not (self.checkpoint / "config.json").is_file():
            raise FileNotFoundError(
                f"{checkpoint}: no config.json; give lerobot-train's pretrained_model/ folder "
                "(OUTPUT_DIR/checkpoints/last/pretrained_model)"
            )
        cfg = PreTrainedConfig.from_pretrained(str(self.checkpoint))
        cfg.device = device
        self.config = cfg
        self.policy = get_policy_class(cfg.type).from_pretrained(str(self.checkpoint), config=cfg)
        self.policy.eval()
        self.pre, self.post = make_pre_post_processors(
            cfg,
            pretrained_path=str(self.checkpoint),
            preprocessor_overrides={"device_processor": {"device": device}},
        )
        feats = cfg.input_features
        self.image_keys = sorted(k for k in feats if k.startswith(IMAGE_FEATURE))
        self.cameras = tuple(k[len(IMAGE_FEATURE) :] for k in self.image_keys)
        self.image_hw = {
            c: tuple(int(v) for v in feats[k].shape[-2:]) for c, k in zip(self.cameras, self.image_keys, strict=True)
        }
        self.state_dim = int(feats[STATE_FEATURE].shape[0])
        self.action_dim = int(cfg.output_features["action"].shape[0])
        self.chunk_size = int(getattr(cfg, "chunk_size", None) or getattr(cfg, "n_action_steps", None) or 1)

    def _image(self, camera: str, image: np.ndarray):
        """H x W x 3 uint8 -> 3 x H x W float in [0, 1] at the trained size (area resize)."""
        torch = self.torch
        x = (
            torch.from_numpy(np.array(image, dtype=np.uint8)).permute(2, 0, 1).float().div_(255.0)
        )  # a copy: frames off the wire are read-only
        hw = self.image_hw[camera]
        if tuple(x.shape[-2:]) != hw:
            x = torch.nn.functional.interpolate(x[None], size=hw, mode="area")[0]
        return x

    def predict_chunk(
        self,
        images: dict[str, np.ndarray],
        state: np.ndarray,
        instruction: str,
        subtask: str = "",
        *,
        seed: int | None = None,
        num_steps: int | None = None,
    ) -> np.ndarray:
        torch = self.torch
        if seed is not None:  # ACT's inference is deterministic; a sampling policy's is then too
            torch.manual_seed(int(seed))
        batch: dict[str, Any] = {f"{IMAGE_FEATURE}{c}": self._image(c, images[c]) for c in self.cameras}
        batch[STATE_FEATURE] = torch.as_tensor(np.asarray(state, dtype=np.float32))
        batch["task"] = instruction
        with torch.inference_mode():
            actions = self.policy.predict_action_chunk(self.pre(batch))
            actions = self.post(actions)
        return np.asarray(actions[0].cpu().numpy(), dtype=np.float64)


def lerobot_server(
    checkpoint: str | Path,
    host: str = "127.0.0.1",
    port: int = 8000,
    device: str = "cpu",
    training_data: dict | None = None,
    embodiment: str = "unknown",
):
    """A PolicyServer for a LeRobot checkpoint, its metadata in the form `eval sim --server` checks.
    `training_data`: the checkpoint's training record (data/provenance.py; study/peer.py reads it from
    the dataset, in our venv), `embodiment` the robot it is for (the dataset's robot_type)."""
    from atomvla_core.serve.protocol import IMAGE_PREFIX
    from atomvla_core.serve.server import PolicyServer

    policy = LeRobotChunkPolicy(checkpoint, device=device)
    meta = {
        "server": f"lerobot-{policy.config.type}",
        "checkpoint": str(checkpoint),
        "cameras": list(policy.cameras),
        "state_dim": policy.state_dim,
        "action_dim": policy.action_dim,
        "action_horizon": policy.chunk_size,
        "image_keys": [IMAGE_PREFIX + c for c in policy.cameras],
        "image_size": list(policy.image_hw[policy.cameras[0]]) if policy.cameras else None,
        "embodiment": embodiment,
        "input_mode": "instruction",  # LeRobot's `task`: the instruction, no subtask
        "training_data": training_data,
    }
    return PolicyServer(policy, policy.cameras, policy.state_dim, meta, host, port)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="lerobot-train's pretrained_model/ folder")
    ap.add_argument("--host", default="127.0.0.1", help="address to bind (default: loopback only)")
    ap.add_argument("--port", type=int, default=8000, help="port (0: any free one, printed when listening)")
    ap.add_argument("--device", default="cpu", help="torch device (default cpu)")
    ap.add_argument("--training-data", type=Path, help="JSON training record to put in the metadata")
    ap.add_argument("--embodiment", default="unknown", help="the robot it is for (e.g. galaxea_r1_lite)")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    try:
        record = json.loads(a.training_data.read_text()) if a.training_data else None
        server = lerobot_server(a.checkpoint, a.host, a.port, a.device, record, a.embodiment)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    server.serve_forever(ready=lambda port: print(f"listening on ws://{a.host}:{port}", flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
