"""Keyboard bindings of `atomvla teleop`: one key, one jog axis or one event.

Translation and rotation are in base_link (x forward, y left, z up; rotations about those axes
through the grasp centre), so a key moves the hand the same way whichever arm is active. The
recording keys are the ones `atomvla record` uses (s, space/enter, f, d, q), so none of the jog
keys collides with them.

The help screen (`help_lines`) is generated from this table: what it says is what the keys do
(tests/unit/test_teleop_jogger.py checks each key against forward kinematics).
"""

from __future__ import annotations

from dataclasses import dataclass

# axis index into the 6-D twist [vx, vy, vz, wx, wy, wz]
AXIS_NAMES = ("+x forward", "+y left", "+z up", "roll (about x)", "pitch (about y)", "yaw (about z)")


@dataclass(frozen=True)
class Jog:
    """Move along one twist axis (0..5) in direction +1 or -1."""

    axis: int
    sign: int

    def __post_init__(self) -> None:
        if self.axis not in range(6) or self.sign not in (-1, 1):
            raise ValueError(f"bad jog axis {self.axis} / sign {self.sign}")


# events (not motion)
GRIPPER_TOGGLE = "gripper_toggle"
SWITCH_ARM = "switch_arm"
SLOWER = "slower"
FASTER = "faster"
HOME = "home"
READY = "ready"
START = "start"
STOP_SUCCESS = "stop_success"
STOP_FAILURE = "stop_failure"
DISCARD = "discard"
QUIT = "quit"

JOG_KEYS: dict[str, Jog] = {
    "i": Jog(0, +1),
    "k": Jog(0, -1),
    "j": Jog(1, +1),
    "l": Jog(1, -1),
    "u": Jog(2, +1),
    "o": Jog(2, -1),
    "U": Jog(3, +1),
    "O": Jog(3, -1),
    "I": Jog(4, +1),
    "K": Jog(4, -1),
    "J": Jog(5, +1),
    "L": Jog(5, -1),
}
EVENT_KEYS: dict[str, str] = {
    "g": GRIPPER_TOGGLE,
    "\t": SWITCH_ARM,
    "a": SWITCH_ARM,
    "-": SLOWER,
    "=": FASTER,
    "+": FASTER,
    "h": HOME,
    "p": READY,
}
RECORD_KEYS: dict[str, str] = {
    "s": START,
    " ": STOP_SUCCESS,
    "\r": STOP_SUCCESS,
    "\n": STOP_SUCCESS,
    "f": STOP_FAILURE,
    "d": DISCARD,
    "q": QUIT,
    "\x03": QUIT,  # ctrl-c in a raw terminal
}


def decode_key(key: str, recording: bool = True) -> Jog | str | None:
    """The Jog or event a key stands for, else None. `recording` False: the record keys only quit."""
    if key in JOG_KEYS:
        return JOG_KEYS[key]
    if key in EVENT_KEYS:
        return EVENT_KEYS[key]
    action = RECORD_KEYS.get(key)
    if action is not None and not recording and action != QUIT:
        return None
    return action


def help_lines(recording: bool = True) -> list[str]:
    """The on-screen key reference, built from JOG_KEYS (each axis: its + and - key)."""
    names = ("x fwd/back", "y left/right", "z up/down", "roll +/-", "pitch +/-", "yaw +/-")
    keys = {(j.axis, j.sign): k for k, j in JOG_KEYS.items()}
    pairs = [f"[{keys[(a, 1)]}/{keys[(a, -1)]}] {names[a]}" for a in range(6)]
    lines = [
        "  ".join(pairs[:3]),
        "  ".join(pairs[3:]),
        "[g] gripper open/close  [tab/a] switch arm  [-/=] speed  [h] home  [p] ready: pointing down over the table",
    ]
    if recording:
        lines.append("[s] start episode  [space/enter] stop: success  [f] stop: failure  [d] discard  [q] quit")
    else:
        lines.append("[q] quit")
    return lines
