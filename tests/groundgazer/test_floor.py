from __future__ import annotations

import pytest
import yaml

from groundgazer.errors import FloorMapError
from groundgazer.floor import default_floor, load_floor, save_floor


def write(tmp_path, data) -> str:
    path = tmp_path / "floor.yaml"
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return str(path)


def base() -> dict:
    return {
        "square_size_m": 0.16667,
        "columns": 24,
        "rows": 18,
        "even_color": "blue",
        "markers": [{"payload": "GG:3,5", "kind": "qr", "square": [3, 5], "up_deg": 90}],
    }


def test_round_trip_keeps_everything(tmp_path):
    floor = default_floor()
    save_floor(floor, tmp_path / "floor.yaml")
    assert load_floor(tmp_path / "floor.yaml") == floor


def test_design_example_loads(tmp_path):
    floor = load_floor(write(tmp_path, base()))
    assert floor.markers[0].square == (3, 5)
    assert floor.square_color(0, 0) == "blue" and floor.square_color(3, 4) == "white"
    assert floor.square_of([0.5, 0.9]) == (2, 5)


def test_default_floor_puts_markers_on_white_squares():
    floor = default_floor()
    assert floor.markers
    assert all(floor.square_color(*m.square) == "white" for m in floor.markers)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.pop("square_size_m"), "square_size_m: missing"),
        (lambda d: d.update(columns="many"), "columns: expected an integer"),
        (lambda d: d.update(square_size_m=-1), "square_size_m: expected a positive number"),
        (lambda d: d.update(even_color="red"), "even_color: expected one of blue, white"),
        (
            lambda d: d["markers"][0].update(square=[30, 5]),
            "markers[0].square: [30, 5] is off the 24x18 grid",
        ),
        (lambda d: d["markers"][0].update(kind="barcode"), "markers[0].kind"),
        (lambda d: d["markers"].append(dict(d["markers"][0], payload="GG:x")), "markers overlap"),
        (
            lambda d: d["markers"].append(dict(d["markers"][0], square=[4, 5])),
            "also used by markers[0]",
        ),
        (
            lambda d: d["markers"][0].update(square="3,5"),
            "markers[0]: square: expected [column, row]",
        ),
        # the marker kind's own rules: an ArUco payload is an id that exists in its dictionary
        (
            lambda d: d["markers"][0].update(kind="aruco", payload="GG:3,5"),
            "markers[0].payload: an aruco payload is the marker id as digits",
        ),
        (
            lambda d: d["markers"][0].update(kind="aruco", payload=250),
            "markers[0].payload: id out of range for DICT_4X4_250 (0..249)",
        ),
        (
            lambda d: d["markers"][0].update(kind="aruco", payload=60, dictionary="DICT_5X5_50"),
            "markers[0].payload: id out of range for DICT_5X5_50 (0..49)",
        ),
        (
            lambda d: d["markers"][0].update(kind="aruco", payload=1, dictionary="DICT_NOPE"),
            "markers[0].dictionary: unknown name 'DICT_NOPE'",
        ),
    ],
)
def test_bad_floor_is_one_line_naming_file_and_field(tmp_path, change, message):
    data = base()
    change(data)
    path = write(tmp_path, data)
    with pytest.raises(FloorMapError) as info:
        load_floor(path)
    text = str(info.value)
    assert message in text
    assert path in text
    assert "\n" not in text


def test_an_aruco_id_at_the_end_of_its_dictionary_loads(tmp_path):
    data = base()
    data["markers"][0].update(kind="aruco", payload=249)  # DICT_4X4_250, the default
    assert load_floor(write(tmp_path, data)).markers[0].payload == "249"


def test_missing_and_unparsable_files(tmp_path):
    with pytest.raises(FloorMapError, match="file not found"):
        load_floor(tmp_path / "none.yaml")
    with pytest.raises(FloorMapError, match="not valid YAML"):
        load_floor(write(tmp_path, "columns: [1, 2"))
