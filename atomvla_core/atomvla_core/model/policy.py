"""AtomVLAPolicy: transform -> normalise -> Qwen3-VL backbone -> DiT flow head -> unnormalise.

    policy = load_policy("runs/ckpt")                       # atomvla_core.model.checkpoint
    chunk = policy.predict_chunk(images, state, "put the red cube into the bowl", "Pick up the red cube")
    # chunk: (N, 14) float64, arm radians + grippers 0..100, step i is t_obs + i * dt

For GRPO: ctx = policy.encode_observations(...) runs the backbone once (cache it per state; with
the backbone frozen it never changes); policy.sample(ctx.repeat(K), sampler=...) runs only the head.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from atomvla_core.model.action_head import DiTActionHead
from atomvla_core.model.action_space import from_model_actions
from atomvla_core.model.backbone import MODEL_INPUT_KEYS, QwenVLBackbone, read_weights_vlm_config
from atomvla_core.model.config import PolicyConfig
from atomvla_core.model.flow import EulerSampler, Sampler, SampleResult, VelocityFn, flow_matching_loss, interpolate
from atomvla_core.model.normalization import Normalizer
from atomvla_core.model.object_probe import ObjectProbe
from atomvla_core.model.processor import PolicyProcessor


@dataclass
class PolicyContext:
    """Everything the head conditions on, for a batch of observations (normalised state)."""

    features: torch.Tensor  # (B, L, D_vlm) H_t
    mask: torch.Tensor  # (B, L) bool
    state: torch.Tensor  # (B, 14) normalised s_t
    # (B, OBJECT_DIMS) the object probe's standardised readout, when the head is conditioned on it
    objects: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.features.shape[0]

    def repeat(self, k: int) -> "PolicyContext":
        """Each observation k times in a row (K candidate chunks per state)."""
        f, m, s = (t.repeat_interleave(k, dim=0) for t in (self.features, self.mask, self.state))
        objects = None if self.objects is None else self.objects.repeat_interleave(k, dim=0)
        return PolicyContext(f, m, s, objects)

    def detach(self) -> "PolicyContext":
        objects = None if self.objects is None else self.objects.detach()
        return PolicyContext(self.features.detach(), self.mask, self.state.detach(), objects)


def _sharded(head: nn.Module) -> bool:
    """Are the head's blocks FSDP2 units (train sft --strategy fsdp)?"""
    try:
        from torch.distributed.fsdp import FSDPModule
    except ImportError:  # a torch without FSDP2
        return False
    return any(isinstance(m, FSDPModule) for m in head.modules())


class AtomVLAPolicy(nn.Module):
    def __init__(
        self,
        config: PolicyConfig,
        processor: PolicyProcessor,
        backbone: QwenVLBackbone,
        head: DiTActionHead,
        normalizer: Normalizer | None = None,
    ) -> None:
        super().__init__()
        self.config = config
        self.processor = processor
        self.backbone = backbone
        self.head = head
        self.normalizer = normalizer or Normalizer.default(config.embodiment)
        if self.normalizer.embodiment != config.embodiment:
            raise ValueError(
                f"the normalization statistics are for {self.normalizer.embodiment}, the policy for {config.embodiment}"
            )
        # wording -> the trained wording of the plan it names, at inference (load_policy sets it
        # from the checkpoint's record; subtasks.known_plans.InstructionMap); None: as given
        self.instruction_map: Callable[[str], str] | None = None
        self.sampler: Sampler = EulerSampler()
        self.object_probe = ObjectProbe(config.head.width, config.head.num_heads) if config.object_probe else None

    # -- construction
    @classmethod
    def build(
        cls,
        config: PolicyConfig,
        *,
        pretrained: bool = True,
        normalizer: Normalizer | None = None,
        dtype: torch.dtype | None = None,
        init_weights: bool = True,
        processor: PolicyProcessor | None = None,
    ) -> "AtomVLAPolicy":
        """A policy with a fresh head; the backbone from `backbone.weights_dir` when set (and pretrained),
        else randomly initialised. Builds on the current default device (use `with torch.device("meta")`).
        init_weights=False leaves parameters uninitialised (the caller loads all of them next)."""
        if not init_weights:
            from transformers.initialization import no_init_weights

            with no_init_weights():
                return cls.build(config, pretrained=pretrained, normalizer=normalizer, dtype=dtype, processor=processor)
        if config.backbone.weights_dir is not None:
            config = config.replace(**{"backbone.vlm_config": read_weights_vlm_config(config.backbone.weights_dir)})
        processor = processor or PolicyProcessor.for_config(config.backbone)
        if config.backbone.weights_dir is not None and pretrained:
            backbone = QwenVLBackbone.from_pretrained(config.backbone, processor.special_token_ids, dtype=dtype)
        else:
            backbone = QwenVLBackbone(config.backbone, processor.special_token_ids)
        policy = cls(config, processor, backbone, DiTActionHead(config.head, config.backbone.hidden_size), normalizer)
        if dtype is not None:
            policy.cast_parameters(dtype)
        return policy

    def cast_parameters(self, dtype: torch.dtype) -> "AtomVLAPolicy":
        """Cast parameters only: rotary-frequency buffers stay float32 (casting them costs accuracy)."""
        for p in self.parameters():
            p.data = p.data.to(dtype)
        return self

    @property
    def device(self) -> torch.device:
        return self.head.action_in.weight.device

    @property
    def chunk_size(self) -> int:
        return self.config.head.chunk_size

    # -- encoding
    def prepare_inputs(
        self, images: Sequence[Mapping[str, np.ndarray]], instructions: Sequence[str], subtasks: Sequence[str]
    ) -> dict[str, torch.Tensor]:
        inputs = self.processor(images, instructions, subtasks)
        return {k: v.to(self.device) for k, v in inputs.items()}

    def encode(self, inputs: Mapping[str, torch.Tensor], state_normalized: torch.Tensor) -> PolicyContext:
        out = self.backbone({k: inputs[k] for k in MODEL_INPUT_KEYS})
        return PolicyContext(
            out.features, out.mask, state_normalized.to(self.device), self.object_estimates(out.features, out.mask)
        )

    def object_estimates(
        self, features: torch.Tensor, mask: torch.Tensor, projected: torch.Tensor | None = None
    ) -> torch.Tensor | None:
        """The probe's standardised readout (B, OBJECT_DIMS) the head is conditioned on, or None when
        it is not (head.object_inputs == 0). Detached: only the probe's own loss trains the probe, so
        the flow loss cannot bend the estimate into something other than where the objects are.
        `projected`: the head's projected context of `features`, if already computed."""
        if not self.config.head.object_inputs:
            return None
        assert self.object_probe is not None  # PolicyConfig checks it
        if projected is None:
            projected = self.head.project_context(features.to(self.head.context_proj.weight.dtype))
        return self.object_probe(projected, mask).detach().float()

    def encode_observations(
        self,
        images: Sequence[Mapping[str, np.ndarray]],
        states: np.ndarray,
        instructions: Sequence[str],
        subtasks: Sequence[str],
    ) -> PolicyContext:
        """Robot-unit observations -> cached backbone features (run the backbone once per observation)."""
        states = np.asarray(states, dtype=np.float64).reshape(-1, self.config.head.state_dim)
        if len(states) != len(images):
            raise ValueError(f"{len(images)} image sets but {len(states)} states")
        state_n = torch.as_tensor(self.normalizer.normalize_state(states), dtype=torch.float32)
        return self.encode(self.prepare_inputs(images, instructions, subtasks), state_n)

    # -- the flow field
    def velocity_fn(self, ctx: PolicyContext) -> VelocityFn:
        """v = A_phi(x, tau; H_t, s_t) with the observation bound: the context projected, and each
        block's cross-attention keys and values computed, once for all denoising steps."""
        projected = self.head.project_context(ctx.features.to(self.head.context_proj.weight.dtype))
        cache = self.head.cache(projected, ctx.mask, ctx.state, ctx.objects)

        def velocity(x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
            return self.head.forward_cached(x, tau, cache)

        return velocity

    def forward(
        self,
        inputs: Mapping[str, torch.Tensor],
        state_normalized: torch.Tensor,
        actions_normalized: torch.Tensor,
        noise: torch.Tensor,
        tau: torch.Tensor,
        objects: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """The SFT loss. noise (B, R, N, A) and tau (B, R): R repeated diffusion steps per sample that
        share one backbone pass (method.md's gradient-variance reduction). With `objects`
        ((B, 4) table positions in metres, (B, 4) validity; needs config.object_probe) it returns
        (flow loss, object-probe loss)."""
        B, R = tau.shape
        out = self.backbone({k: inputs[k] for k in MODEL_INPUT_KEYS})
        context = self.head.project_context(out.features)
        estimates = self.object_estimates(out.features, out.mask, context)
        ctx = PolicyContext(out.features, out.mask, state_normalized.to(self.device), estimates)
        object_loss = None
        if objects is not None:
            if self.object_probe is None:
                raise ValueError("object targets given but the policy has no object probe (config.object_probe)")
            object_loss = self.object_probe.loss(context, ctx.mask, *objects)
        a = actions_normalized.to(self.device).repeat_interleave(R, dim=0)
        eps = noise.to(self.device).reshape(B * R, *noise.shape[2:])
        t = tau.to(self.device).reshape(B * R)
        if _sharded(self.head):
            # FSDP: each DiT block is a sharded unit whose weights exist only inside its own
            # forward, so its keys/values are computed there, for each of the R draws
            rep = lambda x: None if x is None else x.repeat_interleave(R, dim=0)  # noqa: E731
            v = self.head(interpolate(a, eps, t), t, rep(ctx.state), rep(context), rep(ctx.mask), rep(estimates))
        else:
            # The per-sample part of the head (cross-attention keys/values of the context, the state
            # embedding) once per sample, then shared by its R draws: the K/V projection of a long
            # context is most of the head's work, and R copies of it bought nothing.
            cache = self.head.cache(context, ctx.mask, ctx.state, estimates).repeat(R)
            v = self.head.forward_cached(interpolate(a, eps, t), t, cache)
        flow = flow_matching_loss(v, a, eps)
        return flow if object_loss is None else (flow, object_loss)

    # -- sampling
    def sample(
        self,
        ctx: PolicyContext,
        *,
        num_steps: int | None = None,
        noise: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        sampler: Sampler | None = None,
        return_chain: bool = False,
    ) -> SampleResult:
        """Chunks in normalised units from a^(0) = noise ~ N(0, I) (drawn on the CPU for reproducibility)."""
        if noise is None:
            noise = torch.randn((len(ctx), self.chunk_size, self.config.head.action_dim), generator=generator)
        sampler = sampler or self.sampler
        return sampler(
            self.velocity_fn(ctx),
            noise.to(self.device),
            num_steps or self.config.flow.num_steps,
            return_chain=return_chain,
            generator=generator,
        )

    @torch.inference_mode()
    def predict_chunks(
        self,
        images: Sequence[Mapping[str, np.ndarray]],
        states: np.ndarray,
        instructions: Sequence[str],
        subtasks: Sequence[str] | None = None,
        *,
        num_steps: int | None = None,
        seed: int | None = None,
        seeds: Sequence[int] | None = None,
        noise_scale: float | None = None,
        num_samples: int | None = None,
    ) -> np.ndarray:
        """(B, N, 14) chunks in robot units (arm rad, gripper 0..100) for a batch of observations.
        seed: one generator for the whole batch's noise; seeds: one per observation, so row i gets
        exactly the noise of predict_chunk(..., seed=seeds[i]) whatever else is in the batch
        (batched evaluation: an episode's draws do not depend on its neighbours).
        noise_scale: std of the initial noise (default: the config's flow.noise_scale).
        num_samples: chunks drawn per observation and averaged (default: the config's flow.num_samples);
        the backbone runs once, the head K times in one batch."""
        if seed is not None and seeds is not None:
            raise ValueError("give seed (one generator for the batch) or seeds (one per observation), not both")
        was_training = self.training
        self.eval()
        try:
            subtasks = list(subtasks) if subtasks is not None else [""] * len(images)
            if self.instruction_map is not None:
                instructions = [self.instruction_map(t) for t in instructions]
            ctx = self.encode_observations(images, states, instructions, subtasks)
            scale = self.config.flow.noise_scale if noise_scale is None else noise_scale
            k = self.config.flow.num_samples if num_samples is None else int(num_samples)
            if k < 1:
                raise ValueError(f"num_samples must be >= 1, got {k}")
            B = len(ctx)
            shape = (self.chunk_size, self.config.head.action_dim)
            if seeds is not None:
                if len(seeds) != B:
                    raise ValueError(f"{len(seeds)} seeds for {B} observations")
                noise = scale * torch.cat(
                    [torch.randn((k, *shape), generator=torch.Generator().manual_seed(int(s))) for s in seeds]
                )
                gen = None
            else:
                gen = torch.Generator().manual_seed(seed) if seed is not None else None
                noise = scale * torch.randn((B * k, *shape), generator=gen)
            out = self.sample(ctx.repeat(k) if k > 1 else ctx, num_steps=num_steps, noise=noise, generator=gen)
            actions = out.actions.reshape(B, k, *out.actions.shape[1:]).mean(dim=1)
            chunks = self.normalizer.unnormalize_action(actions.double().cpu().numpy())
            states = np.asarray(states, dtype=np.float64).reshape(-1, self.config.head.state_dim)
            return from_model_actions(chunks, states, self.config.action_mode)
        finally:
            self.train(was_training)

    def predict_chunk(
        self,
        images: Mapping[str, np.ndarray],
        state: np.ndarray,
        instruction: str,
        subtask: str = "",
        *,
        num_steps: int | None = None,
        seed: int | None = None,
        noise_scale: float | None = None,
        num_samples: int | None = None,
    ) -> np.ndarray:
        """One observation -> (N, 14) chunk in robot units."""
        return self.predict_chunks(
            [images],
            np.asarray(state)[None],
            [instruction],
            [subtask],
            num_steps=num_steps,
            seed=seed,
            noise_scale=noise_scale,
            num_samples=num_samples,
        )[0]
