"""The policies `eval sim` and `eval bag` score: a checkpoint's VLA, the scripted expert's own plan
(oracle) or the privileged baseline; loading errors become EvalInputError (one line for the user).
The training-seed check (eval/train_seeds.py) runs before any weights load."""

from __future__ import annotations

from pathlib import Path

from atomvla_core.paths import demo_checkpoint

from .errors import EvalInputError

SIM_POLICIES = ("checkpoint", "oracle", "privileged")


def load_checkpoint(checkpoint: str | Path, device: str = "cpu", threads: int = 0):
    """AtomVLAPolicy from a checkpoint directory; CheckpointError -> EvalInputError."""
    import torch

    from atomvla_core.model.checkpoint import CheckpointError, load_policy

    if threads > 0:
        torch.set_num_threads(threads)
    try:
        return load_policy(checkpoint, device=device)
    except CheckpointError as e:
        raise EvalInputError(f"--checkpoint: {e}") from None
    except RuntimeError as e:  # e.g. a CUDA device that is not there
        raise EvalInputError(f"--checkpoint {checkpoint} on --device {device}: {e}") from None


def checkpoint_cameras(checkpoint: str | Path) -> tuple[str, ...]:
    """The cameras a checkpoint's policy sees, from its config.json only (no weights loaded)."""
    from atomvla_core.model.checkpoint import CheckpointError, read_checkpoint_config

    try:
        config, _ = read_checkpoint_config(checkpoint)
    except CheckpointError as e:
        raise EvalInputError(f"--checkpoint: {e}") from None
    except (OSError, ValueError) as e:
        raise EvalInputError(f"--checkpoint {checkpoint}: unreadable config.json ({e})") from None
    return tuple(config.backbone.cameras)


def sim_policy(
    kind: str,
    checkpoint: Path | None,
    cfg,
    *,
    allow_train_seeds: bool = False,
    oracle_chunk_size: int = 10,
    device: str = "cpu",
    threads: int = 0,
) -> tuple[object, str, list[str]]:
    """(policy, label for the report, warnings) of `eval sim --policy KIND` for the episodes of
    `cfg` (a SimEvalConfig)."""
    from .train_seeds import check_eval_seeds

    if kind not in SIM_POLICIES:
        raise EvalInputError(f"--policy {kind!r}: use one of {' | '.join(SIM_POLICIES)}")
    if kind == "oracle":
        if checkpoint is not None:
            raise EvalInputError("--policy oracle replays the scripted expert and takes no --checkpoint; drop it")
        from .oracle import OraclePolicy

        return OraclePolicy(chunk_size=oracle_chunk_size, policy_rate_hz=cfg.policy_rate_hz), "oracle", []
    if checkpoint is None and kind == "checkpoint":
        checkpoint = demo_checkpoint()
    if checkpoint is None:
        raise EvalInputError(f"--policy {kind} needs --checkpoint DIR")
    from atomvla_core.model.checkpoint import CheckpointError, read_training_data

    try:
        training = read_training_data(checkpoint)
    except CheckpointError as e:
        raise EvalInputError(f"--checkpoint: {e}") from None
    seeds = range(cfg.seed, cfg.seed + cfg.episodes)
    warnings = check_eval_seeds(training, seeds, allow_train_seeds=allow_train_seeds, checkpoint=str(checkpoint))
    if kind == "checkpoint":
        return load_checkpoint(checkpoint, device, threads), str(checkpoint), warnings
    import torch

    from atomvla_core.model.privileged import PrivilegedPolicy

    if threads > 0:
        torch.set_num_threads(threads)
    try:
        policy = PrivilegedPolicy.load(checkpoint)
    except CheckpointError as e:
        raise EvalInputError(f"--checkpoint: {e}") from None
    if abs(policy.rate_hz - cfg.policy_rate_hz) > 1e-9:
        warnings.append(
            f"{checkpoint} was trained on {policy.rate_hz:g} Hz chunks, the eval runs --policy-rate {cfg.policy_rate_hz:g}"
        )
    return policy, f"privileged:{checkpoint}", warnings
