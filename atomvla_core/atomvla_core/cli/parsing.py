"""Option values the commands share, parsed one way: WIDTHxHEIGHT sizes and inference delays.
Malformed text raises ValueError naming the option and an example (the CLI prints one line)."""

from __future__ import annotations


def parse_size(text: str | None, option: str = "--image-size", even: bool = False) -> tuple[int, int] | None:
    """'320x180' -> (320, 180); None or '' -> None. `even`: both must be even (video encoders)."""
    if not text:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"{option} {text!r}: use WIDTHxHEIGHT, e.g. 320x180") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"{option} {text!r}: width and height must be positive")
    if even and (w % 2 or h % 2):
        raise ValueError(f"{option} {text!r}: width and height must be positive and even")
    return w, h


def parse_delay(text: str) -> float | None:
    """'measured' -> None (each inference's wall time passes in sim time), else seconds >= 0."""
    if text.strip().lower() == "measured":
        return None
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"--inference-delay {text!r}: use 'measured' or a number of seconds, e.g. 0.1") from None
    if v < 0:
        raise ValueError(f"--inference-delay {v}: must be >= 0")
    return v
