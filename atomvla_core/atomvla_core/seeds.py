"""The project's layout-seed ranges, defined here and nowhere else.

A sim layout is a pure function of (task, seed, perturbation), so a seed names an episode's
table. Seeds in TRAIN_SEEDS may be trained on; DEV_SEEDS is where variants are compared and
chosen; TEST_SEEDS is where each final checkpoint is scored once, and only those numbers go in
tables. `eval sim` refuses a checkpoint's own training seeds (eval/train_seeds.py).
"""

from __future__ import annotations

TRAIN_SEEDS = range(0, 1000)
DEV_SEEDS = range(1000, 5000)
TEST_SEEDS = range(5000, 6000)
HELD_OUT_SEED = DEV_SEEDS.start  # the first seed no committed checkpoint trains on

SPLITS = {"train": TRAIN_SEEDS, "dev": DEV_SEEDS, "test": TEST_SEEDS}


def split_of(seed: int) -> str:
    """'train', 'dev' or 'test' for a seed in the project's ranges, 'beyond' above them."""
    for name, r in SPLITS.items():
        if seed in r:
            return name
    if seed < 0:
        raise ValueError(f"seed {seed}: layout seeds are non-negative")
    return "beyond"


def main(argv: list[str] | None = None) -> int:
    """`python -m atomvla_core.seeds train|dev|test`: prints 'START STOP' of that range (for scripts)."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or args[0] not in SPLITS:
        print(f"usage: python -m atomvla_core.seeds {'|'.join(SPLITS)}", file=sys.stderr)
        return 2
    r = SPLITS[args[0]]
    print(r.start, r.stop)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
