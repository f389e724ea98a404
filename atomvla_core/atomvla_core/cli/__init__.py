"""The `atomvla` command: one thin module per command group.

    root.py      the root app, its groups, UserError, main()
    sim.py       sim snapshot | collect
    annotate.py  annotate
    data.py      bag info | recover, dataset export
    train.py     train plan | world-model | grpo
    train_sft.py train sft
    eval.py      eval sim
    eval_bag.py  eval bag
    eval_libero.py  eval libero, eval libero-pro
    model.py     model info
    serve.py     serve (a policy in openpi's websocket protocol)
    study.py     study run (the issue-27 study pipeline)
    parsing.py   option values shared by the commands (sizes, delays)
    plugins.py   groups other packages register (atomvla_ros: run, eval ros, bag play, record, teleop, viz)
`python -m atomvla_core.cli ...` is the same command (torchrun uses it). `atomvla_core.cli.app`
is the full app, plugins included (loaded on first access).
"""

from __future__ import annotations

from . import annotate, data, eval, eval_bag, eval_libero, model, serve, sim, study, train, train_sft  # noqa: F401  (each registers its commands)
from .root import GROUPS, UserError, main


def __getattr__(name: str):
    if name == "app":
        from .root import full_app

        return full_app()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["GROUPS", "UserError", "app", "main"]
