"""Subtask annotation by a vision-language model over sampled head-camera frames (method.md).

Frames go as JPEG base64 data URLs in OpenAI chat format, each after a text part with its frame
index. The answer is parsed, validated and repaired (validate.py); a rejected answer is re-asked
once with the reason. Accepted answers are cached per episode, keyed by a hash of the sampled
frames, the instruction, the model and the prompt version.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from atomvla_core.data.episode import Episode
from atomvla_core.subtasks.prompts import ANNOTATION_SYSTEM, PROMPT_VERSION, annotation_user_text, reask_text
from atomvla_core.subtasks.schema import AnnotationError, Annotation, SubtaskValidationError
from atomvla_core.subtasks.validate import ValidationConfig, ValidationResult, validate_answer
from atomvla_core.subtasks.vocabulary import object_mentions

log = logging.getLogger("atomvla.subtasks.llm")


class ChatClient(Protocol):
    model: str

    def chat(self, messages: list[dict]) -> str: ...


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "atomvla" / "subtasks"


@dataclass(frozen=True)
class LLMAnnotatorConfig:
    num_frames: int = 12  # sampled frames sent to the model (first and last included)
    camera: str = "head"
    image_max_side: int = 512  # downscale before JPEG: enough to see objects, cheap in tokens
    jpeg_quality: int = 85
    image_detail: str = "low"  # OpenAI's image detail hint; other servers ignore it
    max_reasks: int = 1  # re-ask with the rejection reason this many times
    validation: ValidationConfig = field(default_factory=ValidationConfig)


def sample_frame_indices(num_frames: int, n: int) -> list[int]:
    """n frame indices spread evenly over 0..num_frames-1, first and last included."""
    if num_frames <= 0:
        return []
    n = max(1, min(n, num_frames))
    return sorted({int(round(x)) for x in np.linspace(0, num_frames - 1, n)})


def _jpeg(img: np.ndarray, max_side: int, quality: int) -> bytes:
    import simplejpeg
    from PIL import Image

    h, w = img.shape[:2]
    s = max_side / max(h, w)
    if s < 1.0:
        img = np.asarray(
            Image.fromarray(img).resize((max(1, round(w * s)), max(1, round(h * s))), Image.Resampling.BILINEAR)
        )
    return simplejpeg.encode_jpeg(np.ascontiguousarray(img), quality=quality, colorspace="RGB")


class LLMAnnotator:
    name = "llm"

    def __init__(
        self, client: ChatClient, config: LLMAnnotatorConfig = LLMAnnotatorConfig(), cache_dir: Path | None = None
    ) -> None:
        self.client = client
        self.config = config
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()

    @property
    def model(self) -> str:
        return self.client.model

    def _frames(self, episode: Episode) -> tuple[list[int], np.ndarray]:
        cam = self.config.camera
        if cam not in episode.images or len(episode.images[cam]) == 0:
            have = ", ".join(episode.images) or "none"
            raise AnnotationError(
                f"episode has no '{cam}' camera frames (cameras: {have}); the LLM annotator needs them"
            )
        idx = sample_frame_indices(len(episode), self.config.num_frames)
        return idx, episode.images[cam][idx]

    def cache_key(self, episode: Episode, idx: list[int], frames: np.ndarray) -> str:
        h = hashlib.sha256()
        meta = {
            "prompt": PROMPT_VERSION,
            "model": self.model,
            "instruction": episode.instruction,
            "T": len(episode),
            "fps": float(episode.fps),
            "idx": idx,
            "camera": self.config.camera,
            "max_side": self.config.image_max_side,
        }
        h.update(json.dumps(meta, sort_keys=True).encode())
        h.update(np.ascontiguousarray(frames).tobytes())
        return h.hexdigest()[:32]

    def messages(self, episode: Episode, idx: list[int], frames: np.ndarray) -> list[dict]:
        text = annotation_user_text(
            episode.instruction, len(episode), float(episode.fps), object_mentions(episode.instruction), idx
        )
        parts: list[dict] = [{"type": "text", "text": text}]
        for i, img in zip(idx, frames, strict=True):
            b64 = base64.b64encode(_jpeg(img, self.config.image_max_side, self.config.jpeg_quality)).decode()
            parts.append({"type": "text", "text": f"Frame {i}:"})
            parts.append(
                {
                    "type": "image_url",
                    "image_url": {"url": f"data:image/jpeg;base64,{b64}", "detail": self.config.image_detail},
                }
            )
        return [{"role": "system", "content": ANNOTATION_SYSTEM}, {"role": "user", "content": parts}]

    def _validate(self, answer: str, episode: Episode) -> ValidationResult:
        return validate_answer(answer, len(episode), episode.instruction, config=self.config.validation)

    def _cache_path(self, key: str) -> Path:
        return self.cache_dir / f"{key}.json"

    def _read_cache(self, key: str, episode: Episode) -> ValidationResult | None:
        p = self._cache_path(key)
        if not p.is_file():
            return None
        try:
            answer = json.loads(p.read_text())["answer"]
            return self._validate(answer, episode)
        except (OSError, ValueError, KeyError, TypeError, SubtaskValidationError) as e:
            log.warning("ignoring unusable cache entry %s: %s", p, e)
            return None

    def _write_cache(self, key: str, answer: str, episode: Episode) -> None:
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        doc = {
            "answer": answer,
            "model": self.model,
            "prompt_version": PROMPT_VERSION,
            "instruction": episode.instruction,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        tmp = self._cache_path(key).with_suffix(".tmp")
        tmp.write_text(json.dumps(doc, indent=1))
        os.replace(tmp, self._cache_path(key))

    def annotate(self, episode: Episode) -> Annotation:
        """Validated subtasks of one episode. Raises AnnotationError (SubtaskValidationError for a
        rejected answer, LLMError when the endpoint fails) with the reason."""
        idx, frames = self._frames(episode)
        key = self.cache_key(episode, idx, frames)
        cached = self._read_cache(key, episode)
        if cached is not None:
            return Annotation(cached.subtasks, self.name, self.model, cached.repairs, cached=True)
        msgs = self.messages(episode, idx, frames)
        for attempt in range(self.config.max_reasks + 1):
            answer = self.client.chat(msgs)
            try:
                res = self._validate(answer, episode)
            except SubtaskValidationError as e:
                if attempt >= self.config.max_reasks:
                    suffix = f" (after {attempt} re-ask{'s' if attempt != 1 else ''})" if attempt else ""
                    raise type(e)(e.reason + suffix, e.index) from None
                log.info("answer rejected (%s); re-asking", e.reason)
                msgs = msgs + [
                    {"role": "assistant", "content": answer},
                    {"role": "user", "content": reask_text(e.reason, len(episode))},
                ]
                continue
            self._write_cache(key, answer, episode)
            return Annotation(res.subtasks, self.name, self.model, res.repairs)
        raise AssertionError("unreachable")
