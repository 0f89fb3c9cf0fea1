"""Printable marker sheets at exact scale: one PDF and one PNG per page (A4 by default).

Page 1 is the floor plan (where every marker goes, the world axes and the
origin); the other pages carry the markers at their true printed size, each
with its square ``[i, j]``, its payload and the direction its top edge must
face, crop marks at its corners, and a 100 mm scale bar to check the print.

Lengths are millimetres on the page, measured from the page's top-left
corner (x right, y down).  The PDF draws markers unresampled (exact at any
printer resolution); the PNGs are rendered at ``dpi`` and carry that dpi, so
printing them at 100 % reproduces the sizes too.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from tqdm import tqdm

from groundgazer.errors import FloorMapError
from groundgazer.floor import FloorMap, Marker
from groundgazer.geometry import wrap_deg
from groundgazer.markers import marker_image

log = logging.getLogger(__name__)

A4_MM = (210.0, 297.0)
MARGIN_MM = 12.0
HEADER_MM = 12.0  # title line below the top margin
FOOTER_MM = 16.0  # scale bar above the bottom margin
SCALE_BAR_MM = 100.0
CROP_GAP_MM = 1.5  # crop marks start this far outside the marker corner
CROP_LEN_MM = 4.0
LABEL_ABOVE_MM = 7.0
LABEL_BELOW_MM = 12.0
CELL_GAP_MM = 6.0
MM_PER_INCH = 25.4


@dataclass(frozen=True)
class SheetPlacement:
    """Where one marker is printed: ``page`` (1-based, page 1 is the plan), top-left corner ``x_mm, y_mm`` and edge ``size_mm``."""

    marker: Marker
    page: int
    x_mm: float
    y_mm: float
    size_mm: float

    def box_px(self, dpi: float) -> tuple[float, float, float]:
        """(x, y, size) of the printed marker in pixels of a page image at ``dpi``."""
        scale = dpi / MM_PER_INCH
        return (self.x_mm * scale, self.y_mm * scale, self.size_mm * scale)


@dataclass(frozen=True)
class SheetSet:
    """The files written by ``write_sheets`` and what is on them."""

    pdf_path: Path
    png_paths: tuple[Path, ...]
    placements: tuple[SheetPlacement, ...]
    dpi: int
    page_mm: tuple[float, float]
    scale_bar_mm: tuple[
        float, float, float
    ]  # x, y (top edge), length; the same on every marker page


def direction_text(up_deg: float) -> str:
    """``90`` -> ``"+y"``; the world direction a marker's top edge faces, in words."""
    angle = float(wrap_deg(up_deg))
    names = {0.0: "+x", 90.0: "+y", 180.0: "-x", -90.0: "-y"}
    for value, name in names.items():
        if abs(angle - value) < 1e-6:
            return name
    return f"{angle:g} deg from +x"


def layout_sheets(floor: FloorMap, *, page_mm: tuple[float, float] = A4_MM) -> list[SheetPlacement]:
    """Place every marker on pages 2, 3, ... in a grid of cells (marker + labels + crop marks).

    Raises FloorMapError when a marker does not fit on the page.
    """
    if not floor.markers:
        return []
    width, height = page_mm
    usable_w = width - 2 * MARGIN_MM
    usable_h = height - 2 * MARGIN_MM - HEADER_MM - FOOTER_MM
    size = max(floor.marker_size_m(m) for m in floor.markers) * 1000.0
    cell_w = size + 2 * (CROP_GAP_MM + CROP_LEN_MM)
    cell_h = LABEL_ABOVE_MM + size + LABEL_BELOW_MM
    columns = int((usable_w + CELL_GAP_MM) // (cell_w + CELL_GAP_MM))
    rows = int((usable_h + CELL_GAP_MM) // (cell_h + CELL_GAP_MM))
    if columns < 1 or rows < 1:
        largest = min(
            usable_w - 2 * (CROP_GAP_MM + CROP_LEN_MM), usable_h - LABEL_ABOVE_MM - LABEL_BELOW_MM
        )
        raise FloorMapError(
            f"marker size {size:.1f} mm does not fit on a {width:g}x{height:g} mm page (at most {largest:.0f} mm)"
        )
    left = (width - (columns * cell_w + (columns - 1) * CELL_GAP_MM)) / 2
    top = MARGIN_MM + HEADER_MM
    per_page = columns * rows
    placements = []
    for index, marker in enumerate(floor.markers):
        page, slot = divmod(index, per_page)
        row, column = divmod(slot, columns)
        marker_size = floor.marker_size_m(marker) * 1000.0
        cell_x = left + column * (cell_w + CELL_GAP_MM)
        cell_y = top + row * (cell_h + CELL_GAP_MM)
        placements.append(
            SheetPlacement(
                marker=marker,
                page=page + 2,
                x_mm=cell_x + (cell_w - marker_size) / 2,
                y_mm=cell_y + LABEL_ABOVE_MM + (size - marker_size) / 2,
                size_mm=marker_size,
            )
        )
    return placements


def write_sheets(
    floor: FloorMap,
    out_dir: str | Path,
    *,
    dpi: int = 300,
    page_mm: tuple[float, float] = A4_MM,
    progress: bool = False,
) -> SheetSet:
    """Write ``markers.pdf`` (all pages) and ``page-001.png``, ... at ``dpi`` into ``out_dir``."""
    if floor.markers == ():
        raise FloorMapError("the floor has no markers to print")
    if not 72 <= dpi <= 1200:
        raise FloorMapError(f"dpi: expected 72..1200, got {dpi}")
    placements = layout_sheets(floor, page_mm=page_mm)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pages = max(p.page for p in placements)
    scale_bar = (MARGIN_MM, page_mm[1] - MARGIN_MM - FOOTER_MM + 4.0, SCALE_BAR_MM)
    pdf_path = out_dir / "markers.pdf"
    png_paths = []
    with PdfPages(pdf_path) as pdf:
        for page in tqdm(
            range(1, pages + 1),
            desc="marker sheets",
            unit="page",
            disable=not progress,
            leave=False,
        ):
            figure, axes = _page(page_mm)
            if page == 1:
                _draw_plan(axes, floor, page_mm)
            else:
                _draw_markers(axes, floor, [p for p in placements if p.page == page], page_mm)
                _draw_scale_bar(axes, scale_bar)
            _draw_header(axes, floor, page, pages, page_mm)
            pdf.savefig(figure)
            png_path = out_dir / f"page-{page:03d}.png"
            figure.savefig(png_path, dpi=dpi)
            png_paths.append(png_path)
    for stale in out_dir.glob("page-*.png"):  # pages left over from an earlier, longer run
        if stale not in png_paths and stale.stem[5:].isdigit():
            stale.unlink()
    log.info(
        "wrote %s and %d PNG pages at %d dpi to %s", pdf_path.name, len(png_paths), dpi, out_dir
    )
    return SheetSet(pdf_path, tuple(png_paths), tuple(placements), dpi, page_mm, scale_bar)


# --------------------------------------------------------------------------- drawing
def _page(page_mm: tuple[float, float]):
    # a bare Figure, not pyplot: no global state, safe to use from a server thread
    figure = Figure(figsize=(page_mm[0] / MM_PER_INCH, page_mm[1] / MM_PER_INCH), facecolor="white")
    axes = figure.add_axes((0.0, 0.0, 1.0, 1.0))
    axes.set_xlim(0, page_mm[0])
    axes.set_ylim(page_mm[1], 0)  # millimetres from the top-left corner, y down
    axes.set_axis_off()
    return figure, axes


def _draw_header(
    axes, floor: FloorMap, page: int, pages: int, page_mm: tuple[float, float]
) -> None:
    kinds = ", ".join(sorted({m.kind for m in floor.markers}))
    title = (
        f"GroundGazer floor: {floor.columns} x {floor.rows} squares of {floor.square_size_m * 1000:.1f} mm, "
        f"{len(floor.markers)} {kinds} markers   -   page {page} of {pages}"
    )
    axes.text(MARGIN_MM, MARGIN_MM + 4, title, fontsize=8, va="center", ha="left")
    if page > 1:
        note = "Print at 100 % (actual size, no fit to page). Cut along the crop marks."
        axes.text(MARGIN_MM, MARGIN_MM + 8.5, note, fontsize=7, va="center", ha="left", color="0.3")


def _draw_markers(
    axes, floor: FloorMap, placements: list[SheetPlacement], page_mm: tuple[float, float]
) -> None:
    for placement in placements:
        marker = placement.marker
        x, y, size = placement.x_mm, placement.y_mm, placement.size_mm
        # interpolation "none": the PDF embeds the module grid unresampled at its exact extent;
        # the PNG (Agg) samples it nearest-neighbour.
        axes.imshow(
            marker_image(marker, px_per_module=1),
            cmap="gray",
            vmin=0,
            vmax=255,
            extent=(x, x + size, y + size, y),
            interpolation="none",
        )
        _draw_crop_marks(axes, x, y, size)
        i, j = marker.square
        margin_mm = (floor.square_size_m * 1000.0 - size) / 2
        axes.text(
            x + size / 2,
            y - 3.2,
            f"\u2191 TOP: this edge faces {direction_text(marker.up_deg)}",
            fontsize=7,
            ha="center",
            va="center",
        )
        axes.text(
            x + size / 2,
            y + size + 4.0,
            f"square [{i}, {j}]    payload {marker.payload}",
            fontsize=7.5,
            ha="center",
            va="center",
            weight="bold",
        )
        axes.text(
            x + size / 2,
            y + size + 8.0,
            f"{size:.1f} mm; centre it in its square, {margin_mm:.1f} mm from each edge",
            fontsize=6.5,
            ha="center",
            va="center",
            color="0.3",
        )


def _draw_crop_marks(axes, x: float, y: float, size: float) -> None:
    gap, length = CROP_GAP_MM, CROP_LEN_MM
    for cx, sx in ((x, -1), (x + size, 1)):
        for cy, sy in ((y, -1), (y + size, 1)):
            axes.plot(
                [cx + sx * gap, cx + sx * (gap + length)], [cy, cy], color="black", linewidth=0.4
            )
            axes.plot(
                [cx, cx], [cy + sy * gap, cy + sy * (gap + length)], color="black", linewidth=0.4
            )


def _draw_scale_bar(axes, scale_bar: tuple[float, float, float]) -> None:
    x, y, length = scale_bar
    axes.add_patch(Rectangle((x, y), length, 2.0, facecolor="black", edgecolor="none"))
    for tick in range(0, int(length) + 1, 10):
        axes.plot([x + tick, x + tick], [y + 2.0, y + 3.5], color="black", linewidth=0.4)
    axes.text(
        x + length + 3,
        y + 1.0,
        f"{length:.0f} mm: measure this bar to check the print scale",
        fontsize=7,
        va="center",
    )


def _draw_plan(axes, floor: FloorMap, page_mm: tuple[float, float]) -> None:
    """The floor seen from above, x right and y up, with each marker's square and top direction."""
    width, height = page_mm
    area_w = width - 2 * MARGIN_MM - 10
    area_h = height - 2 * MARGIN_MM - HEADER_MM - 40
    scale = min(area_w / floor.columns, area_h / floor.rows)  # page mm per square
    x0 = (width - floor.columns * scale) / 2
    y_bottom = MARGIN_MM + HEADER_MM + 8 + floor.rows * scale  # page y of world y = 0

    def page_xy(i: float, j: float) -> tuple[float, float]:
        return x0 + i * scale, y_bottom - j * scale

    blue = (40 / 255, 95 / 255, 170 / 255)
    for j in range(floor.rows):
        for i in range(floor.columns):
            px, py = page_xy(i, j + 1)
            color = blue if floor.square_color(i, j) == "blue" else "white"
            axes.add_patch(
                Rectangle((px, py), scale, scale, facecolor=color, edgecolor="0.6", linewidth=0.2)
            )
    for marker in floor.markers:
        i, j = marker.square
        size = floor.marker_size_m(marker) / floor.square_size_m * scale
        cx, cy = page_xy(i + 0.5, j + 0.5)
        axes.add_patch(
            Rectangle(
                (cx - size / 2, cy - size / 2), size, size, facecolor="0.15", edgecolor="none"
            )
        )
        # the marker's top edge in orange: from corner (-1, +1) to (+1, +1) in the marker frame, turned to up_deg
        up = np.deg2rad(marker.up_deg - 90.0)
        ends = (
            np.array([[-1.0, 1.0], [1.0, 1.0]])
            * size
            / 2
            @ np.array([[np.cos(up), np.sin(up)], [-np.sin(up), np.cos(up)]])
        )
        axes.plot(
            cx + ends[:, 0], cy - ends[:, 1], color="orange", linewidth=1.2, solid_capstyle="butt"
        )
        label = f"{i},{j}"
        # white text inside the dark box: size it so the label fits (a glyph is about 0.6 em wide)
        fontsize = min(6.0, 0.9 * size / (0.6 * len(label)) * 72 / MM_PER_INCH)
        if fontsize >= 2.0:
            axes.text(cx, cy, label, fontsize=fontsize, color="white", ha="center", va="center")
    ox, oy = page_xy(0, 0)
    axes.plot([ox], [oy], marker="o", color="red", markersize=4)
    axes.annotate(
        "",
        xy=(ox + 3 * scale, oy + 6),
        xytext=(ox, oy + 6),
        arrowprops={"arrowstyle": "->", "linewidth": 1.0},
    )
    axes.text(ox + 3 * scale + 2, oy + 6, "+x (columns i)", fontsize=7, va="center")
    axes.annotate(
        "",
        xy=(ox - 4, oy - 3 * scale),
        xytext=(ox - 4, oy),
        arrowprops={"arrowstyle": "->", "linewidth": 1.0},
    )
    axes.text(ox - 4, oy - 3 * scale - 2.5, "+y (rows j)", fontsize=7, ha="center")
    axes.text(
        ox, oy + 11, "origin (red dot): the outer corner of square [0, 0]", fontsize=7, va="center"
    )
    lines = [
        "Floor plan seen from above. Dark squares are the markers, labelled with their square [i, j];",
        "the orange edge of each marker is its TOP edge.",
        "Lay each marker centred in its (white) square with its TOP edge towards +y, i.e. towards the top of this plan.",
        f"Square (i, j) covers x in [i, i+1] x {floor.square_size_m * 1000:.1f} mm and y in [j, j+1] x {floor.square_size_m * 1000:.1f} mm.",
    ]
    for k, line in enumerate(lines):
        axes.text(MARGIN_MM, oy + 20 + 5 * k, line, fontsize=7, va="center")
