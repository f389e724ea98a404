"""The LIBERO evaluation protocol of openpi's, OpenVLA-OFT's and starVLA's clients, as constants and
pure functions (numpy + PIL: this module is imported by the LIBERO interpreter and the main one).

Per task: the env is built once with 256x256 cameras and seeded with 7; episode i resets it and
starts from the task's official initial state i; the first WAIT_STEPS steps send DUMMY_ACTION
(objects settle); then at most MAX_STEPS[suite] policy steps, re-planning every `replan` steps
(the first `replan` actions of each answered chunk are executed); success is the env's `done`.
The policy sees both cameras rotated 180 degrees (the renderer's images are upside down) and
resized with padding to its input size, the 8-D state (EEF position, the axis-angle of the EEF
quaternion, the two finger joint positions) and the instruction the env carries.
"""

from __future__ import annotations

import math

import numpy as np

ENV_SEED = 7
CAMERA_RESOLUTION = 256
WAIT_STEPS = 10
DUMMY_ACTION = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0)  # no motion, gripper open
ACTION_DIM = 7  # OSC_POSE: dx, dy, dz, droll, dpitch, dyaw (scaled deltas), gripper -1 open / +1 close
STATE_DIM = 8
DEFAULT_REPLAN = 4  # the paper's chunk of 4
DEFAULT_IMAGE_SIZE = 224  # openpi's resize_size
AGENTVIEW, WRIST = "agentview_image", "robot0_eye_in_hand_image"  # robosuite's camera observables
CAMERA_OBSERVABLES = (AGENTVIEW, WRIST)

MAX_STEPS = {
    "libero_spatial": 220,
    "libero_object": 280,
    "libero_goal": 300,
    "libero_10": 520,
    "libero_90": 400,
}
PRO_SUFFIXES = {"_object": "Obj", "_swap": "Pos", "_lan": "Sem", "_task": "Task"}  # the paper's PRO columns
PRO_BASES = ("libero_goal", "libero_spatial", "libero_10", "libero_object")  # the paper's PRO table order


PROMPT_SOURCES = ("auto", "task", "env")


def prompt_source(suite: str, choice: str = "auto") -> str:
    """Where an episode's instruction comes from: "task" (the suite's task.language, what openpi's
    client sends, the wording LIBERO's datasets carry) or "env" (the BDDL file's (:language ...),
    which the env carries). The PRO _lan and _task suites change only the BDDL's wording (their
    task.language is the original one), so "auto" takes the env's there and task.language elsewhere
    (the BDDL of a standard suite words it differently: "Pick the akita black bowl ..." for "pick up
    the black bowl ...")."""
    if choice not in PROMPT_SOURCES:
        raise ProtocolError(f"--prompt: expected one of {', '.join(PROMPT_SOURCES)}, got {choice!r}")
    if choice != "auto":
        return choice
    return "env" if suite.endswith(("_lan", "_task")) and base_suite(suite) != suite else "task"


class ProtocolError(ValueError):
    """A suite, policy answer or observation the protocol cannot take (the message says which)."""


def base_suite(suite: str) -> str:
    """The standard suite whose step budget a suite uses: a PRO suite (e.g. libero_spatial_lan) uses its base's."""
    if suite in MAX_STEPS:
        return suite
    for suffix in PRO_SUFFIXES:
        if suite.endswith(suffix) and suite[: -len(suffix)] in PRO_BASES:
            return suite[: -len(suffix)]
    known = sorted(MAX_STEPS) + sorted(b + s for b in PRO_BASES for s in PRO_SUFFIXES)
    raise ProtocolError(f"unknown LIBERO suite {suite!r}; the protocol knows: {', '.join(known)}")


def max_steps(suite: str) -> int:
    return MAX_STEPS[base_suite(suite)]


def quat_to_axis_angle(quat_xyzw: np.ndarray) -> np.ndarray:
    """Axis-angle (3,) of a unit quaternion in robosuite's (x, y, z, w) order; zero for no rotation.
    The angle is 2 acos(w) in [0, 2 pi): the convention the published clients feed their policies."""
    q = np.asarray(quat_xyzw, dtype=np.float64).copy()
    w = min(max(float(q[3]), -1.0), 1.0)
    den = math.sqrt(1.0 - w * w)
    if math.isclose(den, 0.0):
        return np.zeros(3)
    out: np.ndarray = q[:3] * 2.0 * math.acos(w) / den
    return out


def robot_state(obs: dict) -> np.ndarray:
    """The 8-D state: EEF position, axis-angle of the EEF quaternion, the two finger joint positions."""
    try:
        parts = (obs["robot0_eef_pos"], quat_to_axis_angle(obs["robot0_eef_quat"]), obs["robot0_gripper_qpos"])
    except KeyError as e:
        raise ProtocolError(f"the env's observation has no {e.args[0]!r}; is this a LIBERO Panda env?") from None
    state = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1) for p in parts])
    if state.shape != (STATE_DIM,):
        raise ProtocolError(f"the 8-D state came out with shape {state.shape}")
    return state


def resize_with_pad(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """uint8 HxWx3 -> height x width x 3: resized keeping its aspect ratio (PIL bilinear), centred on
    black. The same pixels as openpi-client's image_tools.resize_with_pad (tested against it)."""
    from PIL import Image

    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = (255 * img).astype(np.uint8) if np.issubdtype(img.dtype, np.floating) else img.astype(np.uint8)
    h, w = img.shape[:2]
    if (h, w) == (height, width):
        return img
    ratio = max(w / width, h / height)
    rh, rw = int(h / ratio), int(w / ratio)
    resized = Image.fromarray(img).resize((rw, rh), resample=Image.Resampling.BILINEAR)
    canvas = Image.new(resized.mode, (width, height), 0)
    canvas.paste(resized, (max(0, int((width - rw) / 2)), max(0, int((height - rh) / 2))))
    return np.asarray(canvas)


def camera_image(obs: dict, name: str, size: int) -> np.ndarray:
    """One camera as the policy gets it: rotated 180 degrees, resized with padding to size x size."""
    if name not in obs or obs[name] is None:
        raise ProtocolError(f"the observation has no {name!r} image (was the camera rendered for this step?)")
    return resize_with_pad(np.ascontiguousarray(np.asarray(obs[name])[::-1, ::-1]), size, size)


def policy_input(obs: dict, prompt: str, image_size: int = DEFAULT_IMAGE_SIZE) -> dict:
    """The request openpi's LIBERO client sends (observation/image, observation/wrist_image,
    observation/state, prompt)."""
    return {
        "observation/image": camera_image(obs, AGENTVIEW, image_size),
        "observation/wrist_image": camera_image(obs, WRIST, image_size),
        "observation/state": robot_state(obs),
        "prompt": str(prompt),
    }


def check_actions(actions: object) -> np.ndarray:
    """A policy's answer as an (n, 7) float array, or a ProtocolError that says what is wrong."""
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == ACTION_DIM:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != ACTION_DIM or a.shape[0] < 1:
        raise ProtocolError(
            f"the policy answered actions of shape {a.shape}; LIBERO's Panda takes (horizon, 7) OSC_POSE deltas "
            "with the gripper last (-1 open, +1 close): is the policy trained on LIBERO's embodiment?"
        )
    if not np.all(np.isfinite(a)):
        raise ProtocolError("the policy answered non-finite actions")
    return a
