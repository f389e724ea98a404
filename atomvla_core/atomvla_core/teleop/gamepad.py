"""Gamepad teleop through Linux evdev (`atomvla teleop --device gamepad`).

Default mapping (an Xbox/PlayStation-style pad as the kernel's `xpad`/`hid-playstation` driver
reports it; base_link axes as for the keyboard):

    left stick    up/down = x forward/back, left/right = y left/right
    right stick   up/down = z up/down, left/right = yaw
    d-pad         up/down = pitch, left/right = roll
    A (south)  gripper open/close      B (east)  home      X (west)  ready      Y (north)  switch arm
    (buttons by position, as the kernel's gamepad API names them; a driver that reports X/Y by
    label instead, as xpad historically does, swaps ready and switch arm: remap with GamepadMapping)
    LB / RB    slower / faster         START  start episode     SELECT  stop: success     MODE  stop: failure

Sticks are analog (a deadzone from the device's `flat`, else 10 %); the state is resent to the
jogger at a fixed rate while the device is open, so a held stick keeps moving and a lost device
stops the hand within key_hold_s. GamepadState turns evdev events into a twist and actions (no
device needed: tests feed it events); GamepadReader owns the device, reopens it when it comes
back and reports why it is not moving.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .keymap import (
    FASTER,
    GRIPPER_TOGGLE,
    HOME,
    READY,
    SLOWER,
    START,
    STOP_FAILURE,
    STOP_SUCCESS,
    SWITCH_ARM,
)

# evdev codes (linux/input-event-codes.h), so this module imports without evdev
EV_KEY, EV_ABS = 1, 3
ABS_X, ABS_Y, ABS_RX, ABS_RY, ABS_HAT0X, ABS_HAT0Y = 0, 1, 3, 4, 16, 17
BTN_SOUTH, BTN_EAST, BTN_NORTH, BTN_WEST = 304, 305, 307, 308
BTN_TL, BTN_TR, BTN_SELECT, BTN_START, BTN_MODE = 310, 311, 314, 315, 316


@dataclass(frozen=True)
class GamepadMapping:
    # abs code -> (twist axis 0..5, sign): stick "up" reports negative values, hence the signs
    axes: dict[int, tuple[int, int]] = field(
        default_factory=lambda: {
            ABS_Y: (0, -1),  # left stick up: +x
            ABS_X: (1, -1),  # left stick left: +y
            ABS_RY: (2, -1),  # right stick up: +z
            ABS_RX: (5, -1),  # right stick left: +yaw
            ABS_HAT0Y: (4, -1),  # d-pad up: +pitch
            ABS_HAT0X: (3, 1),  # d-pad right: +roll
        }
    )
    buttons: dict[int, str] = field(
        default_factory=lambda: {
            BTN_SOUTH: GRIPPER_TOGGLE,
            BTN_EAST: HOME,
            BTN_WEST: READY,
            BTN_NORTH: SWITCH_ARM,
            BTN_TL: SLOWER,
            BTN_TR: FASTER,
            BTN_START: START,
            BTN_SELECT: STOP_SUCCESS,
            BTN_MODE: STOP_FAILURE,
        }
    )
    deadzone: float = 0.1  # of full scale, where the device reports no `flat`


@dataclass
class AxisRange:
    min: int
    max: int
    flat: int = 0


class GamepadState:
    """evdev events -> the current twist in [-1, 1]^6 and the button actions pressed."""

    def __init__(self, ranges: dict[int, AxisRange], mapping: GamepadMapping = GamepadMapping()) -> None:
        self.mapping = mapping
        self.ranges = ranges
        self._values = np.zeros(6)

    def apply(self, type_: int, code: int, value: int) -> list[str]:
        """One event; returns the actions of buttons pressed by it (press, not release)."""
        if type_ == EV_ABS and code in self.mapping.axes:
            axis, sign = self.mapping.axes[code]
            self._values[axis] = sign * self._normalise(code, value)
        elif type_ == EV_KEY and value == 1 and code in self.mapping.buttons:
            return [self.mapping.buttons[code]]
        return []

    def _normalise(self, code: int, value: int) -> float:
        r = self.ranges.get(code)
        if r is None or r.max <= r.min:
            return float(np.clip(value, -1, 1))  # a hat: -1, 0, 1
        mid, half = 0.5 * (r.max + r.min), 0.5 * (r.max - r.min)
        x = (value - mid) / half
        dead = r.flat / half if r.flat > 0 else self.mapping.deadzone
        if abs(x) <= dead:
            return 0.0
        return float(np.clip(np.sign(x) * (abs(x) - dead) / (1.0 - dead), -1.0, 1.0))

    def twist(self) -> np.ndarray:
        return self._values.copy()

    def release_all(self) -> None:
        self._values[:] = 0.0


class GamepadReader:
    """Reads one evdev device in a thread; `poll()` returns (twist, actions, problem or None).

    path None: the first device with a left stick and a south button. A device that disappears
    (unplugged, permissions) zeroes the twist, says why, and is reopened once it is back."""

    def __init__(self, path: str | None = None, mapping: GamepadMapping = GamepadMapping()) -> None:
        self.path = path
        self.mapping = mapping
        self.state: GamepadState | None = None
        self.problem: str | None = "no gamepad opened yet"
        self.name = ""
        self._actions: list[str] = []
        self._dev = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gamepad", daemon=True)

    def start(self) -> "GamepadReader":
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            dev = self._dev
        if dev is not None:
            try:
                dev.close()  # unblocks read_loop
            except OSError:
                pass

    def poll(self) -> tuple[np.ndarray, list[str], str | None]:
        with self._lock:
            actions, self._actions = self._actions, []
            twist = self.state.twist() if self.state is not None and self.problem is None else np.zeros(6)
            return twist, actions, self.problem

    def _find(self):
        import evdev

        paths = [self.path] if self.path else evdev.list_devices()
        for p in paths:
            try:
                dev = evdev.InputDevice(p)
            except OSError as e:
                if self.path:
                    raise OSError(f"cannot open {p}: {e.strerror or e}") from None
                continue
            caps = dev.capabilities()
            if ABS_X in [c if isinstance(c, int) else c[0] for c in caps.get(EV_ABS, [])] and BTN_SOUTH in caps.get(
                EV_KEY, []
            ):
                return dev
            dev.close()
        raise OSError("no gamepad found (a device with a stick and an A/south button under /dev/input)")

    def _run(self) -> None:
        try:
            import evdev  # noqa: F401
        except ImportError:
            self.problem = "the gamepad needs the evdev package (pip install evdev; Linux only)"
            return
        while not self._stop.is_set():
            dev = None
            try:
                dev = self._find()
                ranges = {
                    code: AxisRange(info.min, info.max, info.flat) for code, info in dev.capabilities().get(EV_ABS, [])
                }
                with self._lock:
                    self.state = GamepadState(ranges, self.mapping)
                    self.name, self.problem = dev.name, None
                    self._dev = dev
                for ev in dev.read_loop():
                    if self._stop.is_set():
                        break
                    with self._lock:
                        self._actions.extend(self.state.apply(ev.type, ev.code, ev.value))
            except Exception as e:  # unplugged (OSError), or anything else: never a stuck stick
                with self._lock:
                    if self.state is not None:
                        self.state.release_all()
                    why = e.strerror if isinstance(e, OSError) and e.strerror else str(e) or type(e).__name__
                    self.problem = f"gamepad: {why} (holding; plug it back in)"
                time.sleep(1.0)
            finally:
                with self._lock:
                    self._dev = None
                if dev is not None:
                    try:
                        dev.close()
                    except OSError:
                        pass
