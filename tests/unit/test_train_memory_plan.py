"""`atomvla train plan`: memory per GPU from the meta-device model; docs/training.md's table is
this code's output (regenerated here, so the page cannot drift from the rules)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from atomvla_core.model.config import get_policy_config
from atomvla_core.train.memory_plan import Activations, markdown, plan, saved_bytes

DOC = Path(__file__).resolve().parents[2] / "docs" / "training.md"


def test_saved_bytes_counts_what_autograd_keeps_without_the_weights():
    lin = torch.nn.Linear(4, 3)
    x = torch.randn(5, 4, requires_grad=True)
    # Linear saves its input for the weight gradient (5 x 4 fp32) and its weight (excluded)
    assert saved_bytes(lambda: lin(x), list(lin.parameters())) == 5 * 4 * 4
    y = torch.randn(5, 4, requires_grad=True)
    assert saved_bytes(lambda: (y * y).sum(), []) == 5 * 4 * 4  # the same tensor saved twice counts once


def test_checkpointing_keeps_backbone_inputs_and_all_of_the_head():
    act = Activations(
        per_layer={"text": 100, "vision": 40, "head": 10},
        layers={"text": 3, "vision": 2, "head": 4},
        input_bytes={"text": 5, "vision": 2, "head": 1},
    )
    assert act.total(2, checkpointing=False) == 2 * (300 + 80 + 40)
    assert act.total(2, checkpointing=True) == 2 * (3 * 5 + 2 * 2 + 40 + 100)


def test_fsdp_shards_the_training_state_and_ddp_replicates_it():
    rows, facts = plan(get_policy_config("tiny"), batch=2, gpus=(1, 4))
    by = {(r.strategy, r.gpus): r for r in rows}
    assert facts["trainable"] > 0 and facts["largest_unit"] > 0
    assert by["ddp", 4].optimizer == by["ddp", 1].optimizer == 8 * facts["trainable"]
    assert by["fsdp", 4].optimizer == 8 * facts["trainable"] // 4
    assert by["fsdp", 4].total < by["ddp", 4].total and by["fsdp", 4].in_flight > 0
    assert by["ddp", 1].activations == by["fsdp", 4].activations > 0


@pytest.mark.slow
def test_the_documented_table_is_what_the_plan_computes_for_the_4b_config():
    rows, facts = plan(get_policy_config("qwen3vl-4b"), batch=8, gpus=(1, 8, 16), checkpointing=(False, True))
    text = DOC.read_text()
    table = re.search(r"<!-- plan:begin[^\n]*-->\n(.*?)<!-- plan:end -->", text, re.S)
    assert table is not None, "docs/training.md lost its plan markers"
    assert table.group(1) == markdown("qwen3vl-4b", rows, facts), (
        "docs/training.md is out of date: paste `atomvla train plan --with-no-checkpointing` between the markers"
    )
    by = {(r.strategy, r.gpus, r.checkpointing): r for r in rows}
    assert by["ddp", 8, True].total > 70 * 2**30  # the point: DDP does not fit 80 GB cards
    assert by["fsdp", 8, True].total < 20 * 2**30


def test_cli_refuses_bad_gpu_counts():
    from atomvla_core.cli import app

    r = CliRunner().invoke(app, ["train", "plan", "--config", "tiny", "--gpus", "0,x"])
    # the CLI's UserError is printed as one line by main(); here it arrives as the exception
    assert r.exit_code != 0 and "--gpus '0,x'" in str(r.exception)
