"""3Dconnexion SpaceMouse teleop through pyspacemouse (HID; `atomvla teleop --device spacemouse`).

The cap's six axes in pyspacemouse's ROS convention (x forward, y left, z up; roll, pitch, yaw
about them) are the hand's twist in base_link, one for one: push the cap forward and the hand
goes forward, twist it left and the hand yaws left. Left button: gripper open/close; right
button: switch arm. Axes under `deadzone` count as 0 (a released cap rests a little off zero).
SpaceMouseReader has GamepadReader's poll() interface: the console renews the twist each loop,
so a lost device stops the hand within the hold time, and the screen says why.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from .keymap import GRIPPER_TOGGLE, SWITCH_ARM

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
BUTTON_ACTIONS = (GRIPPER_TOGGLE, SWITCH_ARM)  # by button index: left, right


def twist_of(state, deadzone: float = 0.05) -> np.ndarray:
    """A pyspacemouse SpaceMouseState (ROS convention) -> twist in [-1, 1]^6 (base_link)."""
    v = np.array([float(getattr(state, a)) for a in AXES])
    v[np.abs(v) < deadzone] = 0.0
    return np.clip(v, -1.0, 1.0)


class ButtonEdges:
    """Button states -> actions of the buttons that went down since the last call."""

    def __init__(self, actions: tuple[str, ...] = BUTTON_ACTIONS) -> None:
        self.actions = actions
        self._last: list[int] = []

    def __call__(self, buttons) -> list[str]:
        now = [int(b) for b in buttons]
        last = self._last + [0] * (len(now) - len(self._last))
        self._last = now
        return [
            self.actions[i]
            for i, (a, b) in enumerate(zip(last, now, strict=True))
            if b and not a and i < len(self.actions)
        ]


class SpaceMouseReader:
    """Reads the first SpaceMouse in a thread; poll() -> (twist, actions, problem or None)."""

    def __init__(self, deadzone: float = 0.05, rate_hz: float = 100.0, stale_s: float = 0.2) -> None:
        self.deadzone = deadzone
        self.stale_s = stale_s
        self.period = 1.0 / rate_hz
        self.problem: str | None = "no SpaceMouse opened yet"
        self._twist = np.zeros(6)
        self._actions: list[str] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="spacemouse", daemon=True)

    def start(self) -> "SpaceMouseReader":
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()

    def poll(self) -> tuple[np.ndarray, list[str], str | None]:
        with self._lock:
            actions, self._actions = self._actions, []
            return (self._twist.copy() if self.problem is None else np.zeros(6)), actions, self.problem

    def _run(self) -> None:
        try:
            import pyspacemouse
            from pyspacemouse import AxisConvention
        except Exception as e:  # ImportError, or easyhid without libhidapi
            self.problem = f"the SpaceMouse needs pyspacemouse and libhidapi ({e})"
            return
        edges = ButtonEdges()
        while not self._stop.is_set():
            try:
                with pyspacemouse.open(axis_convention=AxisConvention.ROS) as dev:
                    with self._lock:
                        self.problem = None
                    last_t, last_seen = -1.0, time.monotonic()
                    while not self._stop.is_set():
                        state = dev.read()
                        for _ in range(64):  # drain what queued up (one HID report per read)
                            t_before = state.t
                            state = dev.read()
                            if state.t == t_before:
                                break
                        now = time.monotonic()
                        if state.t != last_t:
                            last_t, last_seen = state.t, now
                        twist = twist_of(state, self.deadzone)
                        with self._lock:
                            # a wireless puck out of range leaves the receiver up and the last
                            # deflection in the state: no report for stale_s while deflected = lost
                            if np.any(twist) and now - last_seen > self.stale_s:
                                self._twist[:] = 0.0
                                self.problem = f"SpaceMouse: no report for {now - last_seen:.1f} s (holding)"
                            else:
                                self._twist = twist
                                self.problem = None
                            self._actions.extend(edges(state.buttons))
                        time.sleep(self.period)
            except Exception as e:  # not found, unplugged, no permission on /dev/hidraw*
                with self._lock:
                    self._twist[:] = 0.0
                    self.problem = f"SpaceMouse: {e} (holding; plug it in / check /dev/hidraw permissions)"
                time.sleep(1.0)
