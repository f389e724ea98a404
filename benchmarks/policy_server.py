"""What `atomvla serve` adds to an inference: the loopback round trip through openpi's protocol
against the same policy called in process, same checkpoint, same inputs, in one run.

    .venv/bin/python benchmarks/policy_server.py [--quick] [--calls 50] [--checkpoint CKPT]

Each request carries two 224 x 224 x 3 uint8 images (openpi's LIBERO keys: observation/image and
observation/wrist_image; the demo checkpoint reads the first) and the 14-D state. Rows:
  in process     policy.predict_chunk (the baseline)
  served         RemotePolicy.infer over ws://127.0.0.1 (pack, send, decode, infer, pack, receive)
  transport only the same requests to a server whose policy returns a fixed chunk: the protocol's
                 own cost, free of the model's run-to-run noise
Medians over --calls after 3 warm-up calls. Target (issue 28): < 2 ms added. Prints, does not assert.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


class FixedChunk:
    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None, num_steps=None):
        return np.zeros((10, 14))


def _median_ms(fn, calls: int) -> float:
    for _ in range(3):
        fn()
    ts = []
    for _ in range(calls):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 calls")
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--checkpoint", default=None, help="default: checkpoints/demo")
    a = ap.parse_args()
    calls = 10 if a.quick else a.calls
    from atomvla_core.paths import demo_checkpoint
    from atomvla_core.serve.client import RemotePolicy
    from atomvla_core.serve.server import PolicyServer, checkpoint_server

    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (224, 224, 3), dtype=np.uint8)
    wrist = rng.integers(0, 255, (224, 224, 3), dtype=np.uint8)
    state = np.linspace(-0.5, 0.5, 14)
    prompt, subtask = "put the red cube into the bowl", "Pick up the red cube"
    req = {"observation/image": img, "observation/wrist_image": wrist, "observation/state": state}
    req |= {"prompt": prompt, "subtask": subtask, "seed": 0}

    server = checkpoint_server(a.checkpoint or demo_checkpoint(), "127.0.0.1", 0)
    server.start()
    policy = server.policy
    local = _median_ms(lambda: policy.predict_chunk({"head": img}, state, prompt, subtask, seed=0), calls)
    with RemotePolicy(f"ws://127.0.0.1:{server.port}") as remote:
        served = _median_ms(lambda: remote.infer(req), calls)
    server.stop()

    fixed = PolicyServer(FixedChunk(), ("head", "wrist_right"), 14, {"server": "fixed"}, "127.0.0.1", 0)
    fixed.start()
    with RemotePolicy(f"ws://127.0.0.1:{fixed.port}") as remote:
        transport = _median_ms(lambda: remote.infer(req), calls)
    fixed.stop()
    kib = sum(x.nbytes for x in (img, wrist)) / 1024
    print(f"policy server round trip: {calls} calls, two 224x224 images ({kib:.0f} KiB) + 14-D state, loopback")
    print(f"in process       {local:8.2f} ms  (median)")
    print(f"served           {served:8.2f} ms  added {served - local:+.2f} ms ({served / local:.2f}x)")
    print(f"transport only   {transport:8.2f} ms  (the protocol's own cost; target < 2 ms added)")


if __name__ == "__main__":
    main()
