"""``floor make``: the floor map it writes, its one-line errors, and that a made floor localizes like the default."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import matplotlib
import numpy as np
import pytest
import yaml

from groundgazer.cli import main
from groundgazer.errors import FloorMapError
from groundgazer.floor import default_floor, load_floor
from groundgazer.floormaker import make_floor
from groundgazer.localize import localize_frames
from groundgazer.markers import marker_modules
from groundgazer.sim import Simulator, preset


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
def _position_errors_mm(floor, *, frames: int, seed: int):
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


# --------------------------------------------------------------------------- golden output of `floor make`
# The bytes `floor make` writes, pinned so that refactoring the marker code cannot change a printed
# sheet or a floor.yaml unnoticed.  Made by `_floor_make_digests` (below) on commit 913a73e, before the
# marker package existed.  The sheets' bytes also depend on matplotlib (its version is in the PDF and
# PNG metadata, and it rasterises the text), so they are compared only under the version that made
# them; the floor.yaml and the marker module grids do not depend on matplotlib and are always compared.
# After a deliberate change (or a matplotlib upgrade) print the new values with
#   .venv/bin/python -c "from tests.groundgazer.test_floormaker import print_golden; print_golden()"
GOLDEN_MATPLOTLIB = "3.11.2"
FLOOR_MAKE_CASES = {
    "qr": ["--columns", "6", "--rows", "4", "--square-mm", "100", "--dpi", "100"],
    "aruco": [
        "--kind",
        "aruco",
        "--columns",
        "6",
        "--rows",
        "4",
        "--square-mm",
        "100",
        "--marker-size-mm",
        "50",
        "--dpi",
        "100",
    ],
    "aruco-5x5-every-1": [
        "--kind",
        "aruco",
        "--dictionary",
        "DICT_5X5_100",
        "--columns",
        "5",
        "--rows",
        "3",
        "--square-mm",
        "120",
        "--marker-every",
        "1",
        "--even-color",
        "white",
        "--dpi",
        "72",
    ],
}
GOLDEN_FLOOR_MAKE: dict[str, dict[str, str]] = {
    "qr": {
        "floor.yaml": "e6a00434819ae5d7bc640feaa849aca144f927fac1ccf56ed646b71a9abfa24a",
        "modules": "92b2e722ee4342f56e04cd98d7e65a30f89dc0ddb426869bb8541721207335cf",
        "markers.pdf": "a464622e6b0992331b3fa22578ac4884109e8da91b73be0d2525f52793fc9780",
        "page-001.png": "12a38aa22047ba53016894c6b687a8fc11cfe715c4f7b8da72b18dca304c8155",
        "page-002.png": "3e7f5a76ee575a6bb5c2de65c57a6540979b6d9af382d216fdfd8c142e8939f1",
        "page-003.png": "6367f4543539fc32095b672112e664dd1a45762c71a4a2d63dcee7fb8f14bc3c",
    },
    "aruco": {
        "floor.yaml": "e62cde23a1c5561e66af30b2bf7e547b9d77d32c437d81a6f5913d5927b68cb4",
        "modules": "1f37b0452f1780d7958331d9d92bde64720f47f6408b29dff74e1781d5830654",
        "markers.pdf": "c1ce2cb4dbe840501f6f5d48570d9c365a1727f786dcc7e214f1f37487c823cd",
        "page-001.png": "14791797d29b5bab0064763055fb5b51422b57bf06917b0cec968b1090a6b9cf",
        "page-002.png": "94c75b6e6de968132d99d12027f98704488658735b3a6dc94a330a0a4e1732ca",
    },
    "aruco-5x5-every-1": {
        "floor.yaml": "f1772706b722ff7513e8b5ad8e6c32c23070cfb257e10b7dddf8caa9199addb4",
        "modules": "083aa7fd35def2092a9dcb721c1d834e77a9bc1e181d0fffa30fa202a700a503",
        "markers.pdf": "d4a8a1edb218100a3a976fac0cb4827cd3d91abd21ea81a5e250ef14d08e4726",
        "page-001.png": "1ee3a1fb76d8777b502e4cf0460fdc60f242a0ebb4175170099d5b27ba5eb6d2",
        "page-002.png": "713d0f5cd950170e5974fa784aebbda04eb85de0806f14d69735e7358064869e",
        "page-003.png": "caa45121ab6b9f785335a03e582ef90f0ff8752736cfda1df2aabed8cef371bb",
    },
}


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _floor_make_digests(out_dir: Path, extra: list[str]) -> dict[str, str]:
    """sha256 of every file ``floor make`` writes with ``extra``, plus one over the marker module grids."""
    floor_path, sheets = out_dir / "floor.yaml", out_dir / "sheets"
    if main(["floor", "make", *extra, "-o", str(floor_path), "--sheets", str(sheets)]) != 0:
        raise AssertionError(f"floor make {' '.join(extra)} failed")
    digests = {"floor.yaml": _sha256(floor_path.read_bytes())}
    grids = hashlib.sha256()
    for marker in load_floor(floor_path).markers:
        grid = marker_modules(marker)
        grids.update(f"{marker.payload}:{grid.shape}".encode())
        grids.update(np.packbits(grid).tobytes())
    digests["modules"] = grids.hexdigest()
    for path in sorted(sheets.iterdir()):
        digests[path.name] = _sha256(path.read_bytes())
    return digests


def print_golden() -> None:  # pragma: no cover - a tool for updating GOLDEN_FLOOR_MAKE
    import contextlib
    import io
    import os
    import tempfile

    os.environ["SOURCE_DATE_EPOCH"] = "0"
    with tempfile.TemporaryDirectory() as tmp:
        print(f"GOLDEN_MATPLOTLIB = {matplotlib.__version__!r}")
        print("GOLDEN_FLOOR_MAKE = {")
        for name, extra in FLOOR_MAKE_CASES.items():
            (Path(tmp) / name).mkdir()
            with contextlib.redirect_stdout(io.StringIO()):
                digests = _floor_make_digests(Path(tmp) / name, extra)
            print(f"    {name!r}: {digests!r},")
        print("}")


@pytest.mark.parametrize("case", sorted(FLOOR_MAKE_CASES))
def test_floor_make_writes_the_golden_bytes(case, tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")  # the PDF's creation date, else it is the clock
    actual = _floor_make_digests(tmp_path, FLOOR_MAKE_CASES[case])
    golden = GOLDEN_FLOOR_MAKE[case]
    assert sorted(actual) == sorted(golden), "floor make wrote other files"
    for name in ("floor.yaml", "modules"):
        assert actual[name] == golden[name], f"{case}: {name} changed"
    if matplotlib.__version__ != GOLDEN_MATPLOTLIB:
        pytest.skip(
            f"sheet bytes pinned under matplotlib {GOLDEN_MATPLOTLIB}, running {matplotlib.__version__}"
        )
    changed = [name for name in golden if actual[name] != golden[name]]
    assert not changed, f"{case}: these sheet files changed: {changed}"
