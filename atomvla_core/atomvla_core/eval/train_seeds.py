"""`eval sim` against the checkpoint's training data: layouts a policy trained on do not measure
generalisation, so an overlap of eval seeds with the recorded training seeds is refused unless
the user says so (--allow-train-seeds); so is a checkpoint that records no training data at all. Project rule (atomvla_core/seeds.py): seeds >= HELD_OUT_SEED are held out."""

from __future__ import annotations

from collections.abc import Sequence

from atomvla_core.data.provenance import all_training_seeds
from atomvla_core.seeds import HELD_OUT_SEED

from .errors import EvalInputError


def format_seeds(seeds: Sequence[int]) -> str:
    """[0, 1, 2, 5, 7, 8] -> '0-2, 5, 7-8' (messages stay one line for long runs)."""
    s = sorted(set(int(v) for v in seeds))
    parts, i = [], 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and s[j + 1] == s[j] + 1:
            j += 1
        parts.append(str(s[i]) if i == j else f"{s[i]}-{s[j]}")
        i = j + 1
    return ", ".join(parts)


def check_eval_seeds(
    training_data: dict | None,
    eval_seeds: Sequence[int],
    *,
    allow_train_seeds: bool = False,
    checkpoint: str = "the checkpoint",
) -> list[str]:
    """Raise EvalInputError when eval_seeds overlap training_data["seeds"] (unless allowed);
    return warnings (seeds below HELD_OUT_SEED, nothing recorded, an allowed overlap)."""
    warnings: list[str] = []
    seeds = sorted(set(int(s) for s in eval_seeds))
    low = [s for s in seeds if s < HELD_OUT_SEED]
    if low:
        warnings.append(
            f"eval seeds {format_seeds(low)} are below {HELD_OUT_SEED}, the range checkpoints train on; "
            f"held-out layouts are --seed {HELD_OUT_SEED} and up"
        )
    if training_data is None:
        what = (
            f"{checkpoint} records no training data (config.json has no training_data), so the eval seeds "
            "cannot be checked against the layouts it trained on"
        )
        if not allow_train_seeds:
            raise EvalInputError(
                f"{what}. Retrain it with this version (train sft records its data), or pass "
                "--allow-train-seeds to evaluate anyway"
            )
        warnings.append(f"{what}; evaluating anyway (--allow-train-seeds)")
        return warnings
    trained = all_training_seeds(training_data)  # the checkpoint's and its ancestors' (with_lineage)
    overlap = sorted(trained.intersection(seeds))
    if overlap:
        what = (
            f"eval seeds {format_seeds(seeds)} include {len(overlap)} layout(s) {checkpoint} was trained on "
            f"({format_seeds(overlap)}; task {training_data.get('task', '?')})"
        )
        if not allow_train_seeds:
            raise EvalInputError(
                f"{what}: success there measures memorised layouts. Choose seeds it did not train on "
                f"(held-out layouts: --seed {HELD_OUT_SEED} and up), or pass --allow-train-seeds "
                "to evaluate anyway"
            )
        warnings.append(f"{what}; evaluating anyway (--allow-train-seeds)")
    return warnings
