"""``write_dataset`` and ``groundgazer simulate``: the four outputs, consistent with the Simulator."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from groundgazer.cli import main
from groundgazer.floor import load_floor
from groundgazer.poses import read_poses_csv
from groundgazer.rig import load_rig
from groundgazer.sim import SimConfigError, Simulator, preset, write_dataset


def test_write_dataset_matches_the_simulator(tmp_path: Path) -> None:
    cfg = dataclasses.replace(preset("paper"), image_size=(480, 300))
    out = write_dataset(tmp_path / "run", cfg, frames=3, seed=4, progress=False)
    sim = Simulator(cfg, seed=4, frames=3)
    truth = read_poses_csv(out / "ground_truth.csv")
    assert [p.frame for p in truth] == [0, 1, 2]
    for k, row in enumerate(truth):
        expected = sim.truth(k)
        assert row.t == pytest.approx(expected.t, abs=1e-6)
        assert row.x_m == pytest.approx(expected.x_m, abs=1e-7)
        assert row.y_m == pytest.approx(expected.y_m, abs=1e-7)
        assert row.theta_deg == pytest.approx(expected.theta_deg, abs=1e-5)
        assert row.status == expected.status and row.square == expected.square
        frame = cv2.imread(str(out / "frames" / f"{k:06d}.png"))
        assert np.array_equal(frame, sim.render(k))
    rig = load_rig(out / "rig.yaml")
    assert np.allclose(rig.camera.K, sim.rig.camera.K) and rig.camera.size == (480, 300)
    assert rig.crosshair.mode == "laser"
    assert np.allclose(rig.crosshair.expected_px, sim.rig.crosshair.expected_px)
    assert np.allclose(
        rig.require_topdown().H_robot_normalized, sim.rig.require_topdown().H_robot_normalized
    )
    assert rig.mount == sim.mount
    assert load_floor(out / "floor.yaml") == sim.floor


def test_true_rig_maps_the_robot_origin_to_the_crosshair() -> None:
    sim = Simulator(preset("clean"), seed=0, frames=2)
    origin_px = sim.rig.pixels_from_robot(np.zeros((1, 2)))[0]
    assert np.allclose(origin_px, sim.rig.crosshair.expected_px, atol=1e-6)
    # And a robot-frame point 10 cm ahead lands where the true camera sees it in frame 0.
    truth = sim.render_truth(0)
    theta = np.radians(truth.pose.theta_deg)
    ahead_world = np.array(
        [[truth.pose.x_m + 0.1 * np.cos(theta), truth.pose.y_m + 0.1 * np.sin(theta)]]
    )
    assert np.allclose(
        sim.rig.pixels_from_robot(np.array([[0.1, 0.0]])),
        truth.project_world(ahead_world),
        atol=1e-6,
    )


def test_rewriting_a_dataset_drops_frames_of_a_longer_run(tmp_path: Path) -> None:
    cfg = dataclasses.replace(preset("clean"), image_size=(480, 300))
    write_dataset(tmp_path, cfg, frames=3, seed=0, progress=False)
    write_dataset(tmp_path, cfg, frames=2, seed=0, progress=False)
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == ["000000.png", "000001.png"]
    assert len(read_poses_csv(tmp_path / "ground_truth.csv")) == 2


def test_write_dataset_rejects_bad_requests(tmp_path: Path) -> None:
    with pytest.raises(SimConfigError, match="frames"):
        write_dataset(tmp_path / "x", preset("clean"), frames=0, seed=0)
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(SimConfigError, match="not a directory"):
        write_dataset(blocker, preset("clean"), frames=1, seed=0)


def test_cli_simulate_writes_the_four_outputs(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sim"
    assert (
        main(["simulate", "-o", str(out), "--frames", "3", "--preset", "clean", "--seed", "2"]) == 0
    )
    assert sorted(p.name for p in (out / "frames").iterdir()) == [
        "000000.png",
        "000001.png",
        "000002.png",
    ]
    assert len(read_poses_csv(out / "ground_truth.csv")) == 3
    assert load_rig(out / "rig.yaml").topdown is not None
    assert len(load_floor(out / "floor.yaml").markers) > 0
    assert "wrote 3 frames" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--preset", "foggy"], "unknown preset 'foggy'"),
        (["--frames", "0"], "--frames"),
        (["--frames", "-2"], "--frames"),
        (["--seed", "-1"], "seed"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys, args: list[str], message: str
) -> None:
    assert main(["simulate", "-o", str(tmp_path / "out"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("groundgazer simulate: error:") and message in err
    assert len(err.splitlines()) == 1


def test_cli_simulate_drives_on_a_given_floor(tmp_path: Path) -> None:
    from groundgazer.floor import default_floor, save_floor

    floor_path = tmp_path / "aruco.yaml"
    save_floor(default_floor(kind="aruco"), floor_path)
    out = tmp_path / "sim"
    assert (
        main(
            [
                "simulate",
                "-o",
                str(out),
                "--frames",
                "1",
                "--preset",
                "clean",
                "--floor",
                str(floor_path),
            ]
        )
        == 0
    )
    assert load_floor(out / "floor.yaml") == load_floor(floor_path)
    assert {m.kind for m in load_floor(out / "floor.yaml").markers} == {"aruco"}
