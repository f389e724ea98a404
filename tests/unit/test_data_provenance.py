"""Training-data provenance: MCAP metadata (sim collect) -> meta/episodes columns (dataset export)
-> Episode.meta["provenance"] (the SFT reader) -> the checkpoint's training_data summary."""

from __future__ import annotations

import dataclasses

import pyarrow.parquet as pq

from atomvla_core.data.provenance import PROVENANCE_COLUMNS, episode_provenance, summarize_training_data

SIM_EXTRA = {"sim_task": "cube_to_bowl", "sim_seed": "7", "sim_perturbation": "position", "sim_arm": "left"}


def test_episode_provenance_from_sim_metadata_and_from_teleop():
    assert episode_provenance("scripted_expert", SIM_EXTRA) == {
        "source": "scripted_expert",
        "task": "cube_to_bowl",
        "seed": 7,
        "perturbation": "position",
    }
    assert episode_provenance("teleop", {}) == {"source": "teleop", "task": None, "seed": None, "perturbation": None}
    assert episode_provenance("x", {"sim_seed": "seven"})["seed"] is None  # never guessed


def test_summary_lists_sorted_unique_seeds_and_counts_unseeded_episodes():
    def p(seed, pert="none"):
        return {"source": "scripted_expert", "task": "cube_to_bowl", "seed": seed, "perturbation": pert}

    teleop = episode_provenance("teleop", {})
    s = summarize_training_data([p(3), p(1), p(3, "height"), teleop, None])
    assert s == {
        "episodes": 5,
        "task": "cube_to_bowl",
        "seeds": [1, 3],
        "perturbations": ["height", "none"],
        "sources": ["scripted_expert", "teleop"],
        "unseeded_episodes": 2,
    }
    only_teleop = summarize_training_data([teleop, teleop])
    assert "seeds" not in only_teleop and only_teleop["episodes"] == 2  # nothing for eval sim to refuse


def test_export_carries_the_mcap_provenance_into_meta_episodes(tmp_path):
    from atomvla_core.data.extract import ExtractionConfig, plan_episode
    from atomvla_core.data.lerobot import LeRobotDatasetWriter, read_dataset
    from atomvla_core.data.synthetic import write_synthetic_episode

    cfg = ExtractionConfig(image_size=(32, 24))
    small = dict(duration_s=1.0, camera_hz=30.0, joint_hz=100.0, image_size=(32, 24))
    sim = plan_episode(write_synthetic_episode(tmp_path / "sim.mcap", **small).path, cfg)
    sim.metadata = dataclasses.replace(
        sim.metadata, source="scripted_expert", extra=dict(SIM_EXTRA)
    )  # as sim collect writes it
    teleop = plan_episode(write_synthetic_episode(tmp_path / "teleop.mcap", seed=1, **small).path, cfg)
    with LeRobotDatasetWriter(tmp_path / "ds", cfg.fps, cfg.cameras) as w:
        w.add_episode(sim)
        w.add_episode(teleop)
    rows = pq.read_table(tmp_path / "ds/meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [r[PROVENANCE_COLUMNS["seed"]] for r in rows] == [7, None]
    assert rows[0][PROVENANCE_COLUMNS["perturbation"]] == "position"
    eps = read_dataset(tmp_path / "ds", load_images=False)
    assert eps[0].meta["provenance"] == {
        "source": "scripted_expert",
        "task": "cube_to_bowl",
        "seed": 7,
        "perturbation": "position",
    }
    assert eps[1].meta["provenance"]["seed"] is None and eps[1].meta["provenance"]["source"] == "synthetic"
    assert summarize_training_data(e.meta["provenance"] for e in eps)["seeds"] == [7]
