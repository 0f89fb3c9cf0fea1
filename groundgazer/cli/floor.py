"""``groundgazer floor make``: write floor.yaml and printable marker sheets."""

from __future__ import annotations

import argparse
from pathlib import Path

from groundgazer.errors import FloorMapError
from groundgazer.floor import load_floor, save_floor
from groundgazer.floormaker import make_floor
from groundgazer.markers import DEFAULT_KIND, KINDS
from groundgazer.sheets import write_sheets

MAKE_EPILOG = """\
Markers go on white squares, in every N-th row and column pair, with their top edge
facing +y.  {payloads}
--sheets DIR writes DIR/markers.pdf (page 1: the floor plan; then the markers at their
true size with square, payload, orientation, crop marks and a 100 mm scale bar) and one
PNG per page at --dpi.  Print at 100 % (no fit to page) and check the scale bar.

example: groundgazer floor make --columns 24 --rows 18 --square-mm 166.667 -o floor.yaml --sheets sheets/
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "floor", help="make a floor map (floor.yaml) and printable marker sheets"
    )
    children = parser.add_subparsers(dest="floor_command", metavar="WHAT")
    make = children.add_parser(
        "make",
        help="write floor.yaml (and marker sheets) for a chessboard floor",
        description="Write floor.yaml for a blue/white chessboard floor with markers, and printable marker sheets.",
        epilog=MAKE_EPILOG.format(payloads="; ".join(kind.payload_help for kind in KINDS.values())),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    make.add_argument("--columns", type=int, required=True, metavar="C", help="squares along x")
    make.add_argument("--rows", type=int, required=True, metavar="R", help="squares along y")
    make.add_argument(
        "--square-mm", type=float, required=True, metavar="MM", help="square edge in millimetres"
    )
    make.add_argument(
        "--marker-every",
        type=int,
        default=2,
        metavar="N",
        help="a marker in every N-th row and column pair (default 2)",
    )
    make.add_argument(
        "--kind",
        choices=tuple(KINDS),
        default=DEFAULT_KIND,
        help=f"marker kind (default {DEFAULT_KIND})",
    )
    defaults = ", ".join(
        f"{kind.name}: default {kind.default_dictionary}"
        for kind in KINDS.values()
        if kind.default_dictionary
    )
    make.add_argument(
        "--dictionary",
        default=None,
        metavar="DICT",
        help=f"dictionary of the marker kind, for kinds that have one ({defaults})",
    )
    make.add_argument(
        "--marker-size-mm",
        type=float,
        default=None,
        metavar="M",
        help="printed marker edge incl. quiet zone (default 0.6 of a square)",
    )
    make.add_argument(
        "--even-color",
        choices=("blue", "white"),
        default="blue",
        help="colour of squares with i + j even (default blue)",
    )
    make.add_argument("-o", "--output", required=True, metavar="FLOOR", help="floor.yaml to write")
    make.add_argument(
        "--sheets",
        metavar="DIR",
        default=None,
        help="also write printable marker sheets (PDF + PNG) here",
    )
    make.add_argument(
        "--dpi", type=int, default=300, help="resolution of the PNG sheets (default 300)"
    )
    make.add_argument(
        "--force", action="store_true", help="overwrite a different existing floor.yaml"
    )
    make.set_defaults(func=run_make)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def run_make(args: argparse.Namespace) -> int:
    floor = make_floor(
        columns=args.columns,
        rows=args.rows,
        square_m=args.square_mm / 1000.0,
        marker_every=args.marker_every,
        kind=args.kind,
        dictionary=args.dictionary,
        marker_size_m=args.marker_size_mm / 1000.0 if args.marker_size_mm is not None else None,
        even_color=args.even_color,
    )
    output = Path(args.output)
    if output.exists() and not args.force:
        try:
            existing = load_floor(output)
        except FloorMapError:
            existing = None
        if existing != floor:
            raise FloorMapError(
                f"{output} exists and describes a different floor; use --force to overwrite it"
            )
    sheets = write_sheets(floor, args.sheets, dpi=args.dpi, progress=True) if args.sheets else None
    save_floor(floor, output)
    width_m, height_m = floor.size_m
    print(
        f"wrote {output}: {floor.columns} x {floor.rows} squares of {floor.square_size_m * 1000:.1f} mm "
        f"({width_m:.2f} x {height_m:.2f} m), {len(floor.markers)} {args.kind} markers"
    )
    if sheets is not None:
        print(
            f"wrote {sheets.pdf_path} ({len(sheets.png_paths)} pages) and {len(sheets.png_paths)} PNG pages at {sheets.dpi} dpi; "
            "print at 100 % and check the 100 mm scale bar"
        )
    return 0
