"""The policies `eval sim` and `eval bag` score: a checkpoint's VLA, the scripted expert's own plan
(oracle), the privileged baseline, or any policy served in openpi's protocol (server: ours from
`atomvla serve`, or a peer's); loading errors become EvalInputError (one line for the user).
The training-seed check (eval/train_seeds.py) runs before any weights load."""

from __future__ import annotations

from pathlib import Path

from atomvla_core.paths import demo_checkpoint

from .errors import EvalInputError

SIM_POLICIES = ("checkpoint", "oracle", "privileged", "server")


def server_metadata(uri: str) -> dict:
    """The metadata a policy server sends on connect (one probe connection), checked for the R1 Lite:
    14-D state and actions, and a chunk size."""
    from atomvla_core.robot.embodiment import R1_LITE
    from atomvla_core.serve.client import RemotePolicy, RemotePolicyError

    try:
        with RemotePolicy(uri, timeout_s=30.0) as probe:
            meta = dict(probe.metadata)
    except RemotePolicyError as e:
        raise EvalInputError(f"--server: {e}") from None
    emb = meta.get("embodiment", R1_LITE.name)
    dims = (meta.get("state_dim", R1_LITE.state_dim), meta.get("action_dim", R1_LITE.action_dim))
    if emb != R1_LITE.name or tuple(int(d) for d in dims) != (R1_LITE.state_dim, R1_LITE.action_dim):
        raise EvalInputError(
            f"--server {uri} serves a {emb} policy ({dims[0]}-D state, {dims[1]}-D actions); the sim is the "
            f"{R1_LITE.name} ({R1_LITE.state_dim}-D state and actions)"
        )
    if not isinstance(meta.get("action_horizon"), int) or meta["action_horizon"] < 1:
        raise EvalInputError(f"--server {uri}: its metadata gives no action_horizon (the chunk size)")
    return meta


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


def build_sim_policy(
    kind: str,
    checkpoint: str | Path | None,
    *,
    oracle_chunk_size: int = 10,
    policy_rate_hz: float = 15.0,
    device: str = "cpu",
    threads: int = 0,
    server: str | None = None,
):
    """The policy object of `eval sim --policy KIND` (no checks of seeds; sim_policy does those).
    Module-level, so functools.partial(build_sim_policy, ...) is the picklable factory that each
    `--workers` process builds its own policy with."""
    if kind == "oracle":
        from .oracle import OraclePolicy

        return OraclePolicy(chunk_size=oracle_chunk_size, policy_rate_hz=policy_rate_hz)
    if kind == "server":
        from atomvla_core.serve.client import RemotePolicy, RemotePolicyError

        try:
            return RemotePolicy(str(server))
        except RemotePolicyError as e:
            raise EvalInputError(f"--server: {e}") from None
    if checkpoint is None:
        raise EvalInputError(f"--policy {kind} needs --checkpoint DIR")
    if kind == "checkpoint":
        return load_checkpoint(checkpoint, device, threads)
    import torch

    from atomvla_core.model.checkpoint import CheckpointError
    from atomvla_core.model.privileged import PrivilegedPolicy

    if threads > 0:
        torch.set_num_threads(threads)
    try:
        return PrivilegedPolicy.load(checkpoint)
    except CheckpointError as e:
        raise EvalInputError(f"--checkpoint: {e}") from None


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
    pol, label, warnings, _ = sim_policy_factory(
        kind,
        checkpoint,
        cfg,
        allow_train_seeds=allow_train_seeds,
        oracle_chunk_size=oracle_chunk_size,
        device=device,
        threads=threads,
        build=True,
    )
    return pol, label, warnings


def sim_policy_factory(
    kind: str,
    checkpoint: Path | None,
    cfg,
    *,
    allow_train_seeds: bool = False,
    oracle_chunk_size: int = 10,
    device: str = "cpu",
    threads: int = 0,
    build: bool = True,
    server: str | None = None,
):
    """(policy or None, label, warnings, factory): the checks of sim_policy, then the policy built
    here (build=True) and/or a picklable factory for worker processes. kind "server": the seeds are
    checked against the training_data the server's metadata gives (like a checkpoint's config)."""
    import functools

    from .train_seeds import check_eval_seeds

    if kind not in SIM_POLICIES:
        raise EvalInputError(f"--policy {kind!r}: use one of {' | '.join(SIM_POLICIES)}")
    warnings: list[str] = []
    if kind == "oracle":
        if checkpoint is not None:
            raise EvalInputError("--policy oracle replays the scripted expert and takes no --checkpoint; drop it")
        label = "oracle"
    elif kind == "server":
        if not server or checkpoint is not None:
            raise EvalInputError(
                "--policy server needs --server ws://HOST:PORT and no --checkpoint (the server has it)"
            )
        meta = server_metadata(server)
        seeds = range(cfg.seed, cfg.seed + cfg.episodes)
        what = f"the policy served at {server}"
        warnings = check_eval_seeds(
            meta.get("training_data"), seeds, allow_train_seeds=allow_train_seeds, checkpoint=what
        )
        label = f"server:{server}" + (f" ({meta['checkpoint']})" if meta.get("checkpoint") else "")
    else:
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
        label = str(checkpoint) if kind == "checkpoint" else f"privileged:{checkpoint}"
    factory = functools.partial(
        build_sim_policy,
        kind,
        None if checkpoint is None else str(checkpoint),
        oracle_chunk_size=oracle_chunk_size,
        policy_rate_hz=cfg.policy_rate_hz,
        device=device,
        threads=threads,
        server=server,
    )
    policy = factory() if build else None
    rate = getattr(policy, "rate_hz", None)
    if kind == "privileged" and rate is not None and abs(rate - cfg.policy_rate_hz) > 1e-9:
        warnings.append(
            f"{checkpoint} was trained on {rate:g} Hz chunks, the eval runs --policy-rate {cfg.policy_rate_hz:g}"
        )
    return policy, label, warnings, factory


def known_plans(
    checkpoint: str | Path | None, task: str, training_data: dict | None = None
) -> tuple[tuple[tuple[str, ...], ...], str | None]:
    """(the subtask plans the policy was trained on, a note): the checkpoint's recorded plans
    (train sft records them; for a served policy its metadata's training_data), else the sim task's
    own plan (the demo checkpoint predates the record; its demos are that plan)."""
    from atomvla_core.sim.tasks import get_task
    from atomvla_core.subtasks.known_plans import trained_plans
    from atomvla_core.subtasks.plan import PlanError, plan_from_template

    if training_data is not None:
        plans = tuple(tuple(str(x) for x in p) for p in (training_data.get("plans") or []) if p)
    else:
        plans = trained_plans(checkpoint) if checkpoint is not None else ()
    if plans:
        return plans, None
    try:
        own = plan_from_template(get_task(task).instruction).steps
    except (PlanError, ValueError) as e:
        return (), f"no trained plans known ({e}): the monitor reads each instruction with its templates"
    return (tuple(own),), (
        f"{checkpoint or 'the policy'} records no trained plans; the monitor maps instructions onto the "
        f"task's own plan {list(own)}"
    )
