"""The wire format of openpi's policy server, so openpi's published client (`openpi-client`:
WebsocketClientPolicy) talks to `atomvla serve` unchanged, and our client to openpi's servers.

A websocket connection; every frame is msgpack. The server sends its metadata (a dict) once on
connect; then each binary frame from the client is one observation dict and the server answers
with one dict holding `actions` (horizon x action_dim). A text frame from the server is an error
message (openpi's client raises it as RuntimeError). numpy arrays travel as maps
{"__ndarray__": True, "data": bytes, "dtype": dtype.str, "shape": shape} and numpy scalars as
{"__npgeneric__": True, "data": value, "dtype": dtype.str}: openpi_client.msgpack_numpy's layout.

Observation keys (what `observation_from_request` accepts):
    openpi LIBERO   observation/image, observation/wrist_image (H x W x 3 uint8),
                    observation/state, prompt
    R1 Lite         observation/images/<camera> for head, wrist_left, wrist_right (uint8),
                    observation/state (14: JOINT_NAMES order), prompt; optional subtask, seed
LIBERO's two images map onto the policy's first and second camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import msgpack
import numpy as np

LIBERO_IMAGE_KEYS = ("observation/image", "observation/wrist_image")
IMAGE_PREFIX = "observation/images/"
STATE_KEY = "observation/state"
PROMPT_KEY = "prompt"
SUBTASK_KEY = "subtask"
SEED_KEY = "seed"
NUM_STEPS_KEY = "num_steps"  # flow Euler steps for this request (absent or 0: the checkpoint's)


class RequestError(ValueError):
    """A request the server cannot answer; the message goes back to the client as it is."""


def _encode(obj: Any) -> Any:
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise TypeError(f"numpy dtype {obj.dtype} cannot be sent")
    if isinstance(obj, np.ndarray):
        a = np.asarray(obj, order="C")  # (ascontiguousarray would make a 0-d array 1-d)
        return {b"__ndarray__": True, b"data": a.tobytes(), b"dtype": a.dtype.str, b"shape": a.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def _decode(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        return np.frombuffer(obj[b"data"], dtype=np.dtype(obj[b"dtype"])).reshape(tuple(obj[b"shape"]))
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, default=_encode)


def unpack(data: bytes) -> Any:
    return msgpack.unpackb(data, object_hook=_decode)


@dataclass(frozen=True)
class Observation:
    images: dict[str, np.ndarray]  # policy camera -> H x W x 3 uint8
    state: np.ndarray
    instruction: str
    subtask: str
    seed: int | None
    num_steps: int | None = None


def _image(key: str, value: Any) -> np.ndarray:
    a = np.asarray(value)
    if a.ndim == 3 and a.shape[0] == 3 and a.shape[-1] != 3:  # C x H x W, as some clients send
        a = a.transpose(1, 2, 0)
    if a.ndim != 3 or a.shape[-1] != 3:
        raise RequestError(f"{key}: expected an H x W x 3 image, got shape {a.shape}")
    if a.dtype != np.uint8:
        raise RequestError(f"{key}: expected uint8 pixels, got {a.dtype}")
    return a


def observation_from_request(
    request: Any, cameras: Sequence[str], state_dim: int, default_instruction: str = ""
) -> Observation:
    """The policy's inputs from one request dict; RequestError says what is wrong with it."""
    if not isinstance(request, Mapping):
        raise RequestError(f"expected a dict of observation keys, got {type(request).__name__}")
    req = {k.decode() if isinstance(k, bytes) else str(k): v for k, v in request.items()}
    images: dict[str, np.ndarray] = {}
    own = {k[len(IMAGE_PREFIX) :]: v for k, v in req.items() if k.startswith(IMAGE_PREFIX)}
    libero = [k for k in LIBERO_IMAGE_KEYS if k in req]
    if own and libero:
        raise RequestError(f"give either {IMAGE_PREFIX}<camera> or {list(LIBERO_IMAGE_KEYS)}, not both")
    if own:
        unknown = sorted(set(own) - set(cameras))
        if unknown:
            raise RequestError(f"unknown cameras {unknown}; this policy reads {list(cameras)}")
        images = {c: _image(IMAGE_PREFIX + c, own[c]) for c in cameras if c in own}
    else:
        for cam, key in zip(cameras, LIBERO_IMAGE_KEYS, strict=False):
            if key in req:
                images[cam] = _image(key, req[key])
    missing = [c for c in cameras if c not in images]
    if missing:
        want = [IMAGE_PREFIX + c for c in missing]
        raise RequestError(f"missing images for cameras {missing} (keys {want}, or {list(LIBERO_IMAGE_KEYS)})")
    if STATE_KEY not in req:
        raise RequestError(f"missing {STATE_KEY!r} ({state_dim} values)")
    try:
        state = np.asarray(req[STATE_KEY], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise RequestError(f"{STATE_KEY}: not numbers ({e})") from None
    if state.shape != (state_dim,):
        raise RequestError(f"{STATE_KEY}: this policy takes {state_dim} values, got {state.size}")
    if not np.all(np.isfinite(state)):
        raise RequestError(f"{STATE_KEY}: NaN or inf at {np.flatnonzero(~np.isfinite(state)).tolist()}")
    prompt = req.get(PROMPT_KEY, default_instruction)
    if isinstance(prompt, bytes):
        prompt = prompt.decode()
    if not isinstance(prompt, str) or not prompt.strip():
        raise RequestError(f"missing {PROMPT_KEY!r}: the instruction text")
    subtask = req.get(SUBTASK_KEY, "")
    if isinstance(subtask, bytes):
        subtask = subtask.decode()
    if not isinstance(subtask, str):
        raise RequestError(f"{SUBTASK_KEY}: expected text, got {type(subtask).__name__}")
    seed = req.get(SEED_KEY)
    if seed is not None:
        try:
            seed = int(seed)
        except (TypeError, ValueError):
            raise RequestError(f"{SEED_KEY}: expected an integer, got {seed!r}") from None
    steps = req.get(NUM_STEPS_KEY)
    if isinstance(steps, np.generic):
        steps = steps.item()
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int)):
        raise RequestError(f"{NUM_STEPS_KEY}: expected an integer, got {steps!r}")
    steps = steps or None  # 0: the checkpoint's
    if steps is not None:
        if not 1 <= steps <= 1000:
            raise RequestError(f"{NUM_STEPS_KEY}: {steps} out of 1..1000")
    return Observation(images, state, prompt.strip(), subtask.strip(), seed, steps)
