"""`atomvla eval bag`: metrics on hand-built recordings with policies whose output is known, the
subtask timeline, damaged bags, bad input, and the command end to end (real tiny checkpoint) on a
bag from our writer and the same content written by the `rosbags` library."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from atomvla_core.data import cdr
from atomvla_core.data.mcap_reader import BagReader
from atomvla_core.data.mcap_writer import EpisodeMetadata, McapEpisodeWriter
from atomvla_core.data.recording_topics import (
    CAMERA_TOPICS,
    INSTRUCTION,
    command_arm,
    command_gripper,
    feedback_arm,
    feedback_gripper,
    recording_topics,
)
from atomvla_core.data.synthetic import Defects, write_synthetic_episode
from atomvla_core.eval.bag_eval import BagEvalConfig, evaluate_bag, evaluate_bags
from atomvla_core.eval.errors import EvalInputError
from atomvla_core.eval.report import write_bag_report
from atomvla_core.eval.rosbags_io import copy_with_rosbags
from atomvla_core.subtasks.annotate import sidecar_path

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
FPS = 15.0
INSTR = "put the red cube into the bowl"
N = 5


def write_constant_bag(
    path: Path,
    duration_s: float,
    command: np.ndarray,
    feedback: np.ndarray,
    cameras=("head", "wrist_left", "wrist_right"),
) -> Path:
    """Constant commands and feedback, cameras at 30 Hz, joints at 100 Hz: every recorded target is `command`."""
    import simplejpeg

    jpeg = simplejpeg.encode_jpeg(np.full((24, 32, 3), 90, np.uint8), quality=90)
    msgs = []
    for cam in cameras:
        for i in range(int(duration_s * 30)):
            t = T0 + int(i / 30 * NS)
            msgs.append((t + 1_000_000, CAMERA_TOPICS[cam], cdr.encode_compressed_image(t, jpeg)))
    for i in range(int(duration_s * 100)):
        t = T0 + int(i / 100 * NS)
        for side, arm, g in (("left", slice(0, 6), 6), ("right", slice(7, 13), 13)):
            msgs.append((t, feedback_arm(side), cdr.encode_joint_state(t, feedback[arm])))
            msgs.append((t, feedback_gripper(side), cdr.encode_joint_state(t, [feedback[g]])))
            if i % 3 == 0:
                msgs.append((t, command_arm(side), cdr.encode_joint_state(t, command[arm])))
                msgs.append((t, command_gripper(side), cdr.encode_joint_state(t, [command[g]])))
    msgs.sort(key=lambda m: m[0])
    with McapEpisodeWriter(path, EpisodeMetadata(instruction=INSTR)) as w:
        for rt in recording_topics(tuple(cameras)):
            w.add_topic(rt.topic, rt.type_name, rt.qos)
        w.write(INSTRUCTION, cdr.encode_string(INSTR), T0)
        for t, topic, data in msgs:
            w.write(topic, data, t)
    return path


class OffsetPolicy:
    """Step i of every chunk = recorded command + arm_offset * (i + 1); grippers fixed values."""

    chunk_size = N

    def __init__(
        self,
        command: np.ndarray,
        arm_offset: np.ndarray,
        grippers=(70.0, 60.0),
        cameras=("head", "wrist_left", "wrist_right"),
        clock=None,
        costs=None,
    ) -> None:
        self.command, self.arm_offset, self.grippers, self.cameras = command, arm_offset, grippers, cameras
        self.calls: list[dict] = []
        self.clock, self.costs = clock, costs

    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None):
        self.calls.append(
            {
                "cams": sorted(images),
                "state": np.array(state),
                "instruction": instruction,
                "subtask": subtask,
                "seed": seed,
            }
        )
        if self.clock is not None:
            self.clock.t += self.costs[(len(self.calls) - 1) % len(self.costs)]
        chunk = np.tile(self.command, (N, 1)) + np.arange(1, N + 1)[:, None] * self.arm_offset[None, :]
        chunk[:, 6], chunk[:, 13] = self.grippers
        return chunk


class RampPolicy:
    """Call k returns step i = 10 k + i on every joint (consecutive chunks disagree by a known amount)."""

    chunk_size = N
    cameras = ("head",)

    def __init__(self) -> None:
        self.k = 0

    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None):
        out = (10.0 * self.k + np.arange(N))[:, None] * np.ones(14)
        self.k += 1
        return out


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def constant_bag(tmp_path_factory) -> tuple[Path, np.ndarray, np.ndarray]:
    d = tmp_path_factory.mktemp("const")
    command = np.linspace(-0.5, 0.5, 14)
    command[6], command[13] = 100.0, 0.0  # left gripper open, right closed
    feedback = command + 0.01
    feedback[6], feedback[13] = 95.0, 3.0
    return write_constant_bag(d / "constant.mcap", 2.0, command, feedback), command, feedback


def test_errors_against_horizon_by_hand(constant_bag):
    path, command, feedback = constant_bag
    offsets = np.zeros(14)
    offsets[:6] = [0.01, -0.02, 0.03, 0.0, 0.05, -0.06]
    offsets[7:13] = 0.1
    pol = OffsetPolicy(command, offsets)
    ev = evaluate_bag(path, pol, BagEvalConfig(fps=FPS))
    T = ev.frames
    assert T == 30  # head frames at 0 .. 59/30 s, grid every 1/15 s: floor(1.967 * 15) + 1
    m = ev.metrics()["horizon_errors"]
    # Every target is the constant command, so step i is off by exactly offset * (i + 1).
    mae = np.array(m["mae_per_step_joint"], dtype=float)
    rmse = np.array(m["rmse_per_step_joint"], dtype=float)
    for i in range(N):
        np.testing.assert_allclose(
            mae[i, list(range(6)) + list(range(7, 13))],
            np.abs(np.r_[offsets[:6], offsets[7:13]]) * (i + 1),
            rtol=1e-9,
            atol=1e-12,
        )
        np.testing.assert_allclose(rmse[i], mae[i], rtol=1e-9, atol=1e-12)  # constant error: RMSE = MAE
    assert mae[:, 6] == pytest.approx([30.0] * N) and mae[:, 13] == pytest.approx([60.0] * N)
    # steps past the end of the recording have no target: chunk t, step i counts while t + i < T
    assert m["targets_per_step"] == [T - i for i in range(N)]
    # arm MAE over all targets: sum_i (T - i)(i + 1) * sum|offsets| / (12 * sum_i (T - i))
    w = np.array([T - i for i in range(N)])
    expected = (w * np.arange(1, N + 1)).sum() * np.abs(offsets).sum() / (12 * w.sum())
    assert m["arm_mae_rad"] == pytest.approx(expected, rel=1e-9)
    assert m["gripper_mae"] == pytest.approx(45.0)
    g = ev.metrics()["gripper_agreement"]
    # left: predicted 70 (open) vs recorded 100 (open) agree; right: 60 (open) vs 0 (closed) disagree
    assert g["left"] == 1.0 and g["right"] == 0.0 and g["overall"] == 0.5
    # the policy saw every camera it asked for, the measured state and the instruction
    assert len(pol.calls) == T
    assert pol.calls[0]["cams"] == ["head", "wrist_left", "wrist_right"]
    np.testing.assert_allclose(pol.calls[3]["state"], feedback)
    assert {c["instruction"] for c in pol.calls} == {INSTR}
    assert [c["seed"] for c in pol.calls[:3]] == [0, 1, 2]


def test_stride_smoothness_and_latency_by_hand(constant_bag):
    path, command, _ = constant_bag
    ramp = RampPolicy()
    ev = evaluate_bag(path, ramp, BagEvalConfig(fps=FPS, stride=2))
    assert ev.chunk_frames.tolist() == list(range(0, ev.frames, 2))
    s = ev.metrics()["smoothness"]
    # chunks 2 frames apart: new chunk starts at 10(k+1), the old one is at 10k + 2 there -> 8
    assert s["boundaries"] == len(ev.chunk_frames) - 1
    assert s["arm_jump_rad"]["mean"] == pytest.approx(8.0) and s["arm_jump_rad"]["max"] == pytest.approx(8.0)
    assert s["arm_overlap_discrepancy_rad"]["mean"] == pytest.approx(8.0)
    assert s["arm_within_chunk_step_rad"]["mean"] == pytest.approx(1.0)
    # with stride 2 chunk t counts at step i while t + i < T
    counts = ev.metrics()["horizon_errors"]["targets_per_step"]
    assert counts == [sum(1 for t in range(0, ev.frames, 2) if t + i < ev.frames) for i in range(N)]

    clock = FakeClock()
    pol = OffsetPolicy(command, np.zeros(14), clock=clock, costs=[0.5, 0.010, 0.020, 0.030])
    ev = evaluate_bag(path, pol, BagEvalConfig(fps=FPS, stride=7), clock=clock)
    lat = ev.metrics()["latency"]
    # frames 0, 7, 14, 21, 28: costs 0.5 (warm-up), 0.01, 0.02, 0.03, 0.5
    assert lat["warmup_ms"] == [pytest.approx(500.0)]
    assert lat["count"] == 4
    assert lat["p50_ms"] == pytest.approx(25.0) and lat["max_ms"] == pytest.approx(500.0)


def _write_sidecar(bag: Path, frames: int, split: int) -> None:
    doc = {
        "tasks": [
            {"instruction": "Pick up the red cube", "start_frame": 0, "end_frame": split - 1},
            {"instruction": "Place the red cube into the bowl", "start_frame": split, "end_frame": frames - 1},
        ],
        "annotator": "heuristic",
        "model": None,
        "repairs": [],
        "num_frames": frames,
        "fps": FPS,
        "instruction": INSTR,
    }
    sidecar_path(bag).write_text(json.dumps(doc))


def test_subtask_timeline_annotated_vs_monitor(tmp_path, monkeypatch):
    from atomvla_core.data import synthetic

    smooth = synthetic.joint_trajectory

    def grasping(t):  # the right gripper closes onto an object (stops at 40) and holds, then the arm lifts
        q = smooth(t)
        t = np.asarray(t)
        q[:, 13] = np.clip(100.0 - 100.0 * (t - 0.8), 40.0, 100.0)
        q[:, 8] = np.clip(1.5 - 1.5 * (t - 2.5), 0.0, 1.5)  # shoulder pitch 1.5 -> 0 rad: the hand 11.9 cm up
        return q

    monkeypatch.setattr(synthetic, "joint_trajectory", grasping)
    # 5 s: the monitor ends "Pick up" once the hand has risen 10 cm after the grasp (at ~1.9 s)
    ep = write_synthetic_episode(tmp_path / "ep.mcap", duration_s=5.0, image_size=(32, 24))
    probe = evaluate_bag(ep.path, RampPolicy(), BagEvalConfig(fps=FPS, subtask_source="none"))
    T = probe.frames
    assert probe.annotated is None and probe.policy_subtasks == [""] * T
    _write_sidecar(ep.path, T, split=20)
    pol = OffsetPolicy(np.zeros(14), np.zeros(14))
    ev = evaluate_bag(ep.path, pol, BagEvalConfig(fps=FPS))  # auto: the annotation feeds the policy
    assert ev.policy_subtask_source == "annotated"
    assert [c["subtask"] for c in pol.calls] == ["Pick up the red cube"] * 20 + ["Place the red cube into the bowl"] * (
        T - 20
    )
    m = ev.metrics()["subtasks"]
    assert m["annotated"]["spans"][1] == {
        "instruction": "Place the red cube into the bowl",
        "start_frame": 20,
        "end_frame": T - 1,
    }
    # the monitor (template plan, same two steps) advances when a gripper closes and holds; its
    # index per frame vs the annotation gives the agreement and the boundary offset
    mon = ev.monitor.index
    first = int(np.flatnonzero(mon >= 1)[0])
    assert m["agreement"]["boundaries"][0]["offset_s"] == pytest.approx((first - 20) / FPS)
    assert m["agreement"]["frame_agreement"] == pytest.approx(float(np.mean(mon == ev.annotated.index)))
    assert ev.monitor.events and "gripper" in ev.monitor.events[0]["reason"]
    # --subtask-source monitor gives the policy what the monitor says instead
    pol2 = OffsetPolicy(np.zeros(14), np.zeros(14))
    evaluate_bag(ep.path, pol2, BagEvalConfig(fps=FPS, subtask_source="monitor"))
    assert [c["subtask"] for c in pol2.calls] == [ev.monitor.instruction_at(k) for k in range(T)]


def test_truncated_bag_is_evaluated_on_its_readable_part(tmp_path):
    ep = write_synthetic_episode(tmp_path / "full.mcap", duration_s=3.0, image_size=(32, 24))
    full = evaluate_bag(ep.path, RampPolicy(), BagEvalConfig(fps=FPS))
    data = ep.path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # the recorder was killed
    ev = evaluate_bag(cut, RampPolicy(), BagEvalConfig(fps=FPS))
    assert 0 < ev.frames < full.frames
    assert ev.damage is not None and ev.damage.truncated and ev.damage.lost_bytes > 0
    assert ev.damage.lost_chunk_span_s and ev.damage.lost_chunk_span_s > 0.3  # the open 0.5 s chunk
    assert "damaged bag" in ev.notes[0] and "bytes" in ev.notes[0]
    result = evaluate_bags([cut], RampPolicy(), BagEvalConfig(fps=FPS))
    index = write_bag_report(result, tmp_path / "report")
    html = index.read_text()
    assert "damaged bag" in html and f"{ev.damage.lost_bytes} of {ev.damage.file_bytes} bytes" in html
    # the report says how to watch the bag in Foxglove: its link, the viz command, the layout
    assert cut.resolve().as_uri() in html and f"atomvla viz {cut}" in html and "atomvla_layout.json" in html
    doc = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert doc["bags"][0]["damage"]["lost_bytes"] == ev.damage.lost_bytes
    assert doc["overall"]["damaged_bags"] == [str(cut)]
    # a corrupt chunk inside a complete file: skipped, said so, the rest evaluated
    bad = bytearray(data)
    chunks = BagReader(ep.path).chunks
    at = chunks[len(chunks) // 2].offset + 200  # inside a chunk's records: its CRC no longer matches
    bad[at : at + 64] = bytes(255 - b for b in bad[at : at + 64])
    (tmp_path / "corrupt.mcap").write_bytes(bytes(bad))
    ev = evaluate_bag(tmp_path / "corrupt.mcap", RampPolicy(), BagEvalConfig(fps=FPS))
    assert ev.frames == full.frames and ev.damage is not None and ev.damage.corrupt_chunks == 1
    assert any("CRC mismatch" in n for n in ev.notes)
    assert ev.extraction["counters"].get("gap_frames_filled:head", 0) > 0


def test_bag_without_needed_topics_says_which(tmp_path):
    wrist = CAMERA_TOPICS["wrist_left"]
    ep = write_synthetic_episode(
        tmp_path / "nowrist.mcap", duration_s=1.0, image_size=(32, 24), defects=Defects(omit_topics=(wrist,))
    )
    with pytest.raises(EvalInputError, match="wrist_left"):
        evaluate_bag(ep.path, OffsetPolicy(np.zeros(14), np.zeros(14)), BagEvalConfig(fps=FPS))
    # a policy that only looks at the head camera can use the same bag
    ev = evaluate_bag(ep.path, OffsetPolicy(np.zeros(14), np.zeros(14), cameras=("head",)), BagEvalConfig(fps=FPS))
    assert ev.frames > 5
    # several bags: the bad one is listed, the good one evaluated
    good = write_synthetic_episode(tmp_path / "good.mcap", duration_s=1.0, image_size=(32, 24))
    res = evaluate_bags([ep.path, good.path], RampPolicy(), BagEvalConfig(fps=FPS))
    assert len(res.bags) == 2 and not res.failures  # RampPolicy sees only the head camera: both usable
    pol = OffsetPolicy(np.zeros(14), np.zeros(14))
    res = evaluate_bags([ep.path, good.path], pol, BagEvalConfig(fps=FPS))
    assert [b.path.name for b in res.bags] == ["good.mcap"]
    assert len(res.failures) == 1 and wrist in res.failures[0][1]
    with pytest.raises(EvalInputError, match="no such file"):
        evaluate_bags([tmp_path / "nope.mcap"], pol)
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(EvalInputError, match="not an MCAP file"):
        evaluate_bags([tmp_path / "junk.mcap"], pol)
    with pytest.raises(EvalInputError, match="stride"):
        BagEvalConfig(stride=0)


# ---- the command, with a real (untrained) tiny checkpoint
@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory) -> Path:
    import torch

    from atomvla_core.model.checkpoint import save_policy
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.model.policy import AtomVLAPolicy

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    save_policy(AtomVLAPolicy.build(get_policy_config("tiny")), path)
    return path


@pytest.fixture
def one_thread():
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)  # deterministic and fast on a shared 2-core machine
    yield
    torch.set_num_threads(n)


def _without_timing(m: dict) -> dict:
    """A bag's metrics minus what legitimately differs between two files: names and wall times."""
    m = json.loads(json.dumps(m))
    for k in ("file", "latency"):
        m.pop(k)
    m["extraction"].pop("source")
    m["subtasks"]["annotated"].pop("source")
    return m


@pytest.mark.slow
def test_eval_bag_command_same_metrics_for_ours_and_rosbags(tmp_path, tiny_checkpoint, one_thread):
    from atomvla_core.cli import app

    ep = write_synthetic_episode(tmp_path / "ours" / "ep.mcap", duration_s=1.5, image_size=(64, 48))
    probe = evaluate_bag(ep.path, RampPolicy(), BagEvalConfig(fps=FPS))
    _write_sidecar(ep.path, probe.frames, split=10)
    rb = copy_with_rosbags(ep.path, tmp_path / "rosbags_copy")
    assert (tmp_path / "rosbags_copy" / "metadata.yaml").is_file()  # a real rosbag2 folder
    out = tmp_path / "report"
    res = CliRunner().invoke(
        app,
        [
            "eval",
            "bag",
            str(ep.path),
            str(tmp_path / "rosbags_copy"),
            "--checkpoint",
            str(tiny_checkpoint),
            "--out",
            str(out),
            "--threads",
            "1",
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "metrics.json").read_text())  # strict JSON (no NaN)
    ours, theirs = doc["bags"]
    assert theirs["file"] == str(rb)
    assert ours["frames"] == theirs["frames"] == probe.frames and ours["chunks"] == probe.frames
    assert ours["subtasks"]["policy_input"] == theirs["subtasks"]["policy_input"] == "annotated"
    assert _without_timing(ours) == _without_timing(theirs)
    assert ours["horizon_errors"]["arm_mae_rad"] > 0  # an untrained policy is not the recording
    assert doc["overall"]["chunks"] == 2 * probe.frames
    html = (out / "index.html").read_text()
    for name in (
        "error_vs_horizon.png",
        "latency.png",
        "bag00_ep_tracks.png",
        "bag00_ep_subtasks.png",
        "bag01_rosbags_copy_error.png",
    ):
        assert f"plots/{name}" in html
        from PIL import Image

        with Image.open(out / "plots" / name) as im:
            assert im.size[0] > 500 and im.size[1] > 250
    # a second run into the same folder needs --overwrite
    res = CliRunner().invoke(
        app, ["eval", "bag", str(ep.path), "--checkpoint", str(tiny_checkpoint), "--out", str(out)]
    )
    assert res.exit_code != 0 and "--overwrite" in str(res.exception)


@pytest.mark.slow
def test_cli_user_mistakes_give_one_line_and_no_traceback(tmp_path, tiny_checkpoint):
    wrist = CAMERA_TOPICS["wrist_right"]
    ep = write_synthetic_episode(
        tmp_path / "nowrist.mcap", duration_s=1.0, image_size=(32, 24), defects=Defects(omit_topics=(wrist,))
    )
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    cases = [
        ([str(ep.path)], wrist),  # the checkpoint's policy looks at the wrist cameras
        ([str(tmp_path / "missing.mcap")], "no such file"),
        ([str(ep.path), "--subtask-source", "sometimes"], "--subtask-source"),
    ]
    for args, expect in cases:
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "atomvla_core.cli",
                "eval",
                "bag",
                *args,
                "--checkpoint",
                str(tiny_checkpoint),
                "--out",
                str(tmp_path / "r"),
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        assert p.returncode == 2, p.stderr
        assert "Traceback" not in p.stderr and expect in p.stderr and p.stderr.startswith("error: ")
        assert not (tmp_path / "r" / "metrics.json").exists()
