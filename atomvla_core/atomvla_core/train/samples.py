"""Episodes -> SFT samples: (images at t, s_t, a_{t:t+N}, instruction, subtask at t), and batching.

Every frame of every episode is one sample; past an episode's end the chunk repeats the last action
(Episode.action_chunk: the robot holds). The collate function runs the policy's processor and
normaliser, so DataLoader workers can do that work.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from atomvla_core.data.episode import Episode
from atomvla_core.model.action_space import to_model_actions
from atomvla_core.model.normalization import Normalizer
from atomvla_core.model.processor import PolicyProcessor


@dataclass
class PolicySample:
    images: dict[str, np.ndarray]  # camera -> (H, W, 3) uint8
    state: np.ndarray  # (14,) robot units
    actions: np.ndarray  # (N, 14) robot units
    instruction: str
    subtask: str
    objects: np.ndarray | None = None  # (4,) object-probe targets in metres (train/object_targets.py)
    objects_valid: np.ndarray | None = None  # (4,) 0/1


class EpisodeSampleDataset(Dataset):
    def __init__(
        self,
        episodes: Sequence[Episode],
        chunk_size: int,
        cameras: Sequence[str],
        object_targets: bool = False,
        action_mode: str = "absolute",
    ) -> None:
        if not episodes:
            raise ValueError("no episodes to train on")
        for i, ep in enumerate(episodes):
            missing = [c for c in cameras if c not in ep.images]
            if missing:
                raise ValueError(
                    f"episode {i} ({ep.instruction!r}) lacks cameras {missing} the policy needs "
                    f"(it has {sorted(ep.images)}); choose a config whose cameras match the dataset"
                )
        self.episodes = list(episodes)
        self.chunk_size = chunk_size
        self.cameras = tuple(cameras)
        self.index = [(e, t) for e, ep in enumerate(self.episodes) for t in range(len(ep))]
        self.action_mode = action_mode  # model/action_space.py: what the head is trained to predict
        self.object_targets = None
        if object_targets:
            from atomvla_core.train.object_targets import episode_object_targets

            self.object_targets = [episode_object_targets(ep) for ep in self.episodes]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> PolicySample:
        e, t = self.index[i]
        ep = self.episodes[e]
        return PolicySample(
            images={c: ep.images[c][t] for c in self.cameras},
            state=ep.state[t],
            actions=to_model_actions(ep.action_chunk(t, self.chunk_size), ep.state[t], self.action_mode),
            instruction=ep.instruction,
            subtask=ep.subtask_at(t),
            objects=None if self.object_targets is None else self.object_targets[e][0][t],
            objects_valid=None if self.object_targets is None else self.object_targets[e][1][t],
        )

    def states_and_actions(self) -> tuple[np.ndarray, np.ndarray]:
        """All frames' states and the head's action targets, for fitting the normaliser (delta
        actions: every chunk step of every frame, since a delta grows along the chunk)."""
        states = np.concatenate([ep.state for ep in self.episodes])
        if self.action_mode == "absolute":
            return states, np.concatenate([ep.action for ep in self.episodes])
        chunks = [
            to_model_actions(
                ep.action[np.minimum(np.arange(len(ep))[:, None] + np.arange(self.chunk_size), len(ep) - 1)],
                ep.state,
                self.action_mode,
            )
            for ep in self.episodes
        ]
        return states, np.concatenate([c.reshape(-1, c.shape[-1]) for c in chunks])


@dataclass
class TrainBatch:
    inputs: dict[str, torch.Tensor]  # backbone inputs (PolicyProcessor output)
    state: torch.Tensor  # (B, 14) normalised
    actions: torch.Tensor  # (B, N, 14) normalised
    objects: tuple[torch.Tensor, torch.Tensor] | None = None  # (B, 4) metres, (B, 4) validity

    def __len__(self) -> int:
        return self.state.shape[0]

    def to(self, device: torch.device | str) -> "TrainBatch":
        return TrainBatch(
            {k: v.to(device) for k, v in self.inputs.items()},
            self.state.to(device),
            self.actions.to(device),
            None if self.objects is None else (self.objects[0].to(device), self.objects[1].to(device)),
        )


class SampleCollator:
    """list[PolicySample] -> TrainBatch (picklable, for DataLoader workers)."""

    def __init__(self, processor: PolicyProcessor, normalizer: Normalizer) -> None:
        self.processor = processor
        self.normalizer = normalizer

    def __call__(self, samples: Sequence[PolicySample]) -> TrainBatch:
        inputs = self.processor(
            [s.images for s in samples], [s.instruction for s in samples], [s.subtask for s in samples]
        )
        state = np.stack([s.state for s in samples])
        actions = np.stack([s.actions for s in samples])
        objects = None
        targets = [s.objects for s in samples]
        valid = [s.objects_valid for s in samples]
        if all(t is not None for t in targets) and all(v is not None for v in valid):
            objects = (
                torch.as_tensor(np.stack(targets), dtype=torch.float32),  # type: ignore[arg-type]
                torch.as_tensor(np.stack(valid), dtype=torch.float32),  # type: ignore[arg-type]
            )
        return TrainBatch(
            inputs,
            torch.as_tensor(self.normalizer.normalize_state(state), dtype=torch.float32),
            torch.as_tensor(self.normalizer.normalize_action(actions), dtype=torch.float32),
            objects,
        )
