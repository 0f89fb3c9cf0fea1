"""``floor make``: the floor map it writes, its one-line errors, and that a made floor localizes like the default."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from groundgazer.cli import main
from groundgazer.errors import FloorMapError
from groundgazer.floor import default_floor, load_floor
from groundgazer.floormaker import make_floor


@pytest.mark.parametrize("kind", ["qr", "aruco"])
def test_default_floor_is_the_paper_layout(kind):
    floor = default_floor(kind=kind)
    assert floor == make_floor(columns=24, rows=18, square_m=1 / 6, kind=kind)
    # every 2nd row, the white square of every column pair, top edge facing +y
    assert [m.square for m in floor.markers[:3]] == [(1, 0), (3, 0), (5, 0)]
    assert floor.markers[12].square == (1, 2) and len(floor.markers) == 108
    assert floor.markers[0].payload == ("GG:1,0" if kind == "qr" else "0")


@pytest.mark.parametrize("even_color", ["blue", "white"])
@pytest.mark.parametrize("marker_every", [1, 2, 3])
def test_markers_lie_on_white_squares_of_the_grid(even_color, marker_every):
    floor = make_floor(
        columns=9, rows=7, square_m=0.2, marker_every=marker_every, even_color=even_color
    )
    assert floor.markers
    for marker in floor.markers:
        i, j = marker.square
        assert floor.contains_square(i, j)
        assert floor.square_color(i, j) == "white"
        assert j % marker_every == 0
        assert marker.payload == f"GG:{i},{j}" and marker.up_deg == 90.0
    # every marker row holds a marker in every column pair (step marker_every)
    rows_with_markers = {m.square[1] for m in floor.markers}
    assert rows_with_markers == set(range(0, 7, marker_every))


def test_aruco_ids_and_marker_size():
    floor = make_floor(
        columns=6, rows=6, square_m=0.2, kind="aruco", dictionary="DICT_5X5_100", marker_size_m=0.15
    )
    assert [m.payload for m in floor.markers] == [str(k) for k in range(len(floor.markers))]
    assert all(m.dictionary == "DICT_5X5_100" and m.size_m == 0.15 for m in floor.markers)
    assert floor.marker_size_m(floor.markers[0]) == 0.15


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"columns": 0}, "columns/rows"),
        ({"square_m": 0.0}, "square size"),
        ({"marker_every": 0}, "marker every"),
        ({"marker_size_m": 0.25}, "must be positive and fit in a 200.0 mm square"),
        ({"kind": "apriltag"}, "kind"),
        (
            {"kind": "aruco", "dictionary": "DICT_4X4_50", "columns": 24, "rows": 18},
            "holds only 50",
        ),
        ({"kind": "aruco", "dictionary": "DICT_NOPE"}, "unknown name"),
    ],
)
def test_bad_settings_are_one_line_errors(kwargs, message):
    arguments = {"columns": 6, "rows": 4, "square_m": 0.2}
    arguments.update(kwargs)
    with pytest.raises(FloorMapError, match=message) as excinfo:
        make_floor(**arguments)
    assert "\n" not in str(excinfo.value)


def test_overlapping_or_off_grid_markers_in_a_floor_file_are_one_line_errors(tmp_path):
    path = tmp_path / "floor.yaml"
    base = {"square_size_m": 0.2, "columns": 4, "rows": 4}
    for markers, message in (
        (
            [{"payload": "GG:1,0", "square": [1, 0]}, {"payload": "GG:x", "square": [1, 0]}],
            "markers overlap",
        ),
        ([{"payload": "GG:9,0", "square": [9, 0]}], "off the 4x4 grid"),
    ):
        path.write_text(yaml.safe_dump({**base, "markers": markers}))
        with pytest.raises(FloorMapError, match=message) as excinfo:
            load_floor(path)
        assert "\n" not in str(excinfo.value)


def test_cli_writes_floor_and_sheets(tmp_path, capsys):
    floor_path, sheets = tmp_path / "floor.yaml", tmp_path / "sheets"
    argv = [
        "floor",
        "make",
        "--columns",
        "6",
        "--rows",
        "4",
        "--square-mm",
        "100",
        "--marker-size-mm",
        "60",
    ]
    argv += ["-o", str(floor_path), "--sheets", str(sheets), "--dpi", "100"]
    assert main(argv) == 0
    assert load_floor(floor_path) == make_floor(columns=6, rows=4, square_m=0.1, marker_size_m=0.06)
    assert (sheets / "markers.pdf").is_file()
    assert sorted(p.name for p in sheets.glob("*.png")) == [
        "page-001.png",
        "page-002.png",
        "page-003.png",
    ]
    out = capsys.readouterr().out
    assert "6 qr markers" in out and "scale bar" in out
    # the same command again is fine (same floor); a different floor needs --force
    assert main(argv) == 0
    different = [
        "floor",
        "make",
        "--columns",
        "8",
        "--rows",
        "4",
        "--square-mm",
        "100",
        "-o",
        str(floor_path),
    ]
    assert main(different) == 2
    assert "--force" in capsys.readouterr().err
    assert main(different + ["--force"]) == 0
    assert load_floor(floor_path).columns == 8


@pytest.mark.parametrize(
    "extra",
    [
        ["--columns", "0", "--rows", "4", "--square-mm", "100"],
        ["--columns", "4", "--rows", "4", "--square-mm", "100", "--marker-size-mm", "120"],
        [
            "--columns",
            "4",
            "--rows",
            "4",
            "--square-mm",
            "400",
            "--marker-size-mm",
            "300",
            "--sheets",
            "S",
        ],
    ],
)
def test_cli_bad_sizes_are_one_line_errors(tmp_path, capsys, extra, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["floor", "make", *extra, "-o", "floor.yaml"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("groundgazer floor: error:") and len(err.splitlines()) == 1
    assert not (tmp_path / "floor.yaml").exists()


# --------------------------------------------------------------------------- made floor in the simulator
def _simulator_and_localizer():
    try:
        from groundgazer.localize import localize_frames
        from groundgazer.sim import Simulator, preset
    except ImportError as exc:  # only while the simulator / localizer are being written
        pytest.skip(f"groundgazer.sim / groundgazer.localize not available yet ({exc})")
    return Simulator, preset, localize_frames


def _position_errors_mm(floor, *, frames: int, seed: int):
    Simulator, preset, localize_frames = _simulator_and_localizer()
    sim = Simulator(dataclasses.replace(preset("paper"), floor=floor), seed=seed, frames=frames)
    poses = localize_frames(
        ((k, k / sim.fps, sim.render(k)) for k in range(frames)), sim.rig, floor
    )
    errors, wrong_squares = [], 0
    for k, pose in enumerate(poses):
        truth = sim.truth(k)
        assert pose.has_pose, f"frame {k}: {pose.status}"
        errors.append(np.hypot(pose.x_m - truth.x_m, pose.y_m - truth.y_m) * 1000)
        wrong_squares += errors[-1] > 500 * floor.square_size_m  # off by half a square or more
    return np.asarray(errors), wrong_squares


@pytest.mark.slow
def test_made_floor_localizes_like_the_default_floor(tmp_path):
    floor_path = tmp_path / "floor.yaml"
    argv = [
        "floor",
        "make",
        "--columns",
        "24",
        "--rows",
        "18",
        "--square-mm",
        "166.6667",
        "--marker-every",
        "3",
    ]
    assert main(argv + ["-o", str(floor_path)]) == 0
    made = load_floor(floor_path)
    assert made != default_floor()
    made_errors, made_wrong = _position_errors_mm(made, frames=16, seed=4)
    default_errors, default_wrong = _position_errors_mm(default_floor(), frames=16, seed=4)
    assert made_wrong == 0 and default_wrong == 0
    assert made_errors.mean() <= max(1.5 * default_errors.mean(), default_errors.mean() + 0.1)
    assert made_errors.max() < 2.0
