"""The text the VLM sees: one Qwen chat turn with the camera images and the task text.

    <|im_start|>user
    head: <|vision_start|><|image_pad|>...<|vision_end|>
    wrist_left: <|vision_start|><|image_pad|>...<|vision_end|>
    wrist_right: <|vision_start|><|image_pad|>...<|vision_end|>
    Task: put the red cube into the bowl
    Subtask: Pick up the red cube<|im_end|>
    <|im_start|>assistant

The input modes of the paper's ablation differ only in the text lines: image_only has neither
line, instruction has the Task line, instruction_subtask has both ("I_t + SI_t"). An empty
subtask (unannotated episode) drops its line, in training and at inference alike.
"""

from __future__ import annotations

from collections.abc import Sequence

from atomvla_core.model.config import INPUT_MODES

IMAGE_PAD = "<|image_pad|>"
VISION_START = "<|vision_start|>"
VISION_END = "<|vision_end|>"
IM_START = "<|im_start|>"
IM_END = "<|im_end|>"
PAD = "<|endoftext|>"


def task_text(instruction: str, subtask: str, mode: str) -> str:
    """The task lines of the prompt for one input mode."""
    if mode not in INPUT_MODES:
        raise ValueError(f"input mode must be one of {INPUT_MODES}, got {mode!r}")
    lines = []
    if mode in ("instruction", "instruction_subtask") and instruction.strip():
        lines.append(f"Task: {instruction.strip()}")
    if mode == "instruction_subtask" and subtask.strip():
        lines.append(f"Subtask: {subtask.strip()}")
    return "\n".join(lines)


def build_prompt(cameras: Sequence[str], tokens_per_image: int, instruction: str, subtask: str, mode: str) -> str:
    """The full prompt, with `tokens_per_image` image placeholders per camera, in camera order."""
    parts = [f"{IM_START}user\n"]
    for cam in cameras:
        parts.append(f"{cam}: {VISION_START}{IMAGE_PAD * tokens_per_image}{VISION_END}\n")
    parts.append(task_text(instruction, subtask, mode))
    parts.append(f"{IM_END}\n{IM_START}assistant\n")
    return "".join(parts)
