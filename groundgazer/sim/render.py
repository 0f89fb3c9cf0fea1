"""Ray casting of the floor with supersampling in space and time.

For every output pixel the viewing ray at the pixel centre (``rays.ray_field``,
computed once per camera and shared) is turned into W by the frame's camera pose
and cut with the floor z = 0: one homography applied to the ray, exact also for
fisheye rays beyond 90 deg.  On a mat that is not flat (``mat.py``) that cut is
moved along the ray onto the height field.  A pixel's n = S x S samples (``ExposureSamples``:
an n-rooks pattern, point-symmetric about the pixel centre) sit along the local
Jacobian of that map (central differences of the exact per-pixel floor points),
and each sample has its own time inside the exposure (stratified, with a
per-pixel jitter), so anti-aliasing and motion blur come from the same samples.
Over one pixel the map is linear to about 1e-6 squares and the pattern is
symmetric, so features land where ``CameraModel.project`` puts them.

Most pixels see one surface through all their samples (one plain square, one
plain cell of a marker's square, or one marker module); they are shaded with
one lookup, with exactly the result full sampling gives (tested).  Only pixels
whose samples may straddle an edge, a module, an object or the laser are shaded
sample by sample.

The laser crosshair (``laser.LaserSpec``) is light on the floor, fixed in the
robot frame: it is evaluated at the same spatial samples in robot coordinates
(the camera moves with the robot, so the laser does not blur) and kept per
surface, because the surface changes its colour and width.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.sim.laser import LaserSamples, LaserSpec
from groundgazer.sim.mat import PaddedHeights
from groundgazer.sim.occlusion import FloorObject
from groundgazer.sim.rays import ExposureSamples, RayField, ray_field
from groundgazer.sim.shading import (
    CELLS_PER_SQUARE,
    PAD_SQUARES,
    FloorShader,
    SurfaceCodes,
    apply_objects,
)

_TILE_ROWS = 128  # rows per tile: numpy call overhead vs. cache (32: 20 % slower, 256: no faster)
PRINT_DETAIL_M = 0.006
_W_MIN = 1.0 / 200.0  # rays meeting the floor farther than 200 camera heights count as misses


@dataclass(frozen=True, eq=False)
class FloorView:
    """One frame's geometry.

    ``R_world_camera`` (3, 3) and ``camera_position_m`` (3,) (with vibration);
    ``robot_xy_m`` (2,), ``theta_rad``: the robot pose at the frame time;
    ``velocity`` (vx m/s, vy m/s, omega rad/s) of the robot at the frame time.
    """

    R_world_camera: np.ndarray
    camera_position_m: np.ndarray
    robot_xy_m: np.ndarray
    theta_rad: float
    velocity: tuple[float, float, float]
    square_size_m: float
    mat: PaddedHeights | None = None  # None: the floor is the plane z = 0

    def homography(self) -> np.ndarray:
        """3x3 M: ray d -> (X, Y) padded square units = (M0 d, M1 d) / M2 d, with M2 d > 0 for rays that go down.

        The floor point of ray d is c + lambda R d with lambda = -c_z / (R d)_z.
        """
        R, c, s = self.R_world_camera, self.camera_position_m, self.square_size_m
        down = -R[2]
        M = np.empty((3, 3))
        M[0] = (c[2] * R[0] - c[0] * R[2]) / s + PAD_SQUARES * down
        M[1] = (c[2] * R[1] - c[1] * R[2]) / s + PAD_SQUARES * down
        M[2] = down
        return M

    def robot_padded(self) -> np.ndarray:
        """The robot origin in padded square units, (2,)."""
        return self.robot_xy_m / self.square_size_m + PAD_SQUARES


@dataclass(frozen=True, eq=False)
class FloorRender:
    """Result of ray casting one frame.

    ``code_sums`` float32 ``(H, W)``: the summed surface codes of each pixel's samples
    (integers); ``laser_index`` int64 ``(N,)`` flat indices of the pixels the laser lights;
    ``laser_light`` float32 ``(N, 4)``: mean laser irradiance over the pixel's samples that
    fell on blue, white, ink and object surfaces.
    """

    code_sums: np.ndarray
    laser_index: np.ndarray
    laser_light: np.ndarray

    def __post_init__(self) -> None:
        if self.laser_light.shape != (len(self.laser_index), 4):
            raise ValueError(
                f"laser_light: expected ({len(self.laser_index)}, 4), got {self.laser_light.shape}"
            )


@dataclass
class _Motion:
    """How the floor under a set of pixels moves during the exposure (flat float32 arrays)."""

    Vx: np.ndarray  # floor velocity the pixel sees (padded squares / s)
    Vy: np.ndarray
    jitter_s: np.ndarray  # per-pixel time shift of all its samples (s)

    def take(self, index: np.ndarray) -> _Motion:
        return _Motion(self.Vx.take(index), self.Vy.take(index), self.jitter_s.take(index))


@dataclass
class _Pixels:
    """Floor maps of a set of pixels (flat float32 arrays), padded square units; motion None without blur."""

    X: np.ndarray
    Y: np.ndarray
    Jxu: np.ndarray
    Jxv: np.ndarray
    Jyu: np.ndarray
    Jyv: np.ndarray
    motion: _Motion | None = None

    def take(self, index: np.ndarray) -> _Pixels:
        fields = (self.X, self.Y, self.Jxu, self.Jxv, self.Jyu, self.Jyv)
        X, Y, Jxu, Jxv, Jyu, Jyv = (a.take(index) for a in fields)
        motion = None if self.motion is None else self.motion.take(index)
        return _Pixels(X, Y, Jxu, Jxv, Jyu, Jyv, motion)


def _laser_samples(
    px: _Pixels, lit: np.ndarray, view: FloorView, laser: LaserSpec, surface: SurfaceCodes
) -> LaserSamples:
    """The lit pixels' floor points and pixel steps in R (metres), ready to take the samples' light."""
    s = view.square_size_m
    rx, ry = view.robot_padded()
    # local padded squares -> robot metres
    c, sn = np.float32(np.cos(view.theta_rad) * s), np.float32(np.sin(view.theta_rad) * s)
    dx, dy = px.X.take(lit) - np.float32(rx), px.Y.take(lit) - np.float32(ry)
    x, y = c * dx + sn * dy, c * dy - sn * dx
    jxu, jxv, jyu, jyv = (a.take(lit) for a in (px.Jxu, px.Jxv, px.Jyu, px.Jyv))
    ju = (c * jxu + sn * jyu, c * jyu - sn * jxu)
    jv = (c * jxv + sn * jyv, c * jyv - sn * jxv)
    codes = (surface.blue, surface.white, surface.ink, surface.object)
    return LaserSamples(laser, lit, x, y, ju, jv, codes)


class FloorRenderer:
    """Ray-casts a floor through one camera; ``render`` only reads shared state (thread-safe)."""

    def __init__(
        self,
        camera: CameraModel,
        shader: FloorShader,
        samples: ExposureSamples,
        *,
        shortcuts: bool = True,
    ) -> None:
        """``shortcuts=False`` shades every pixel sample by sample (slow; tests compare the two)."""
        self.camera = camera
        self.shader = shader
        self.samples = samples
        self.surface: SurfaceCodes = shader.surface
        self.shortcuts = shortcuts
        self._rays: RayField | None = None

    @property
    def rays(self) -> RayField:
        if self._rays is None:
            self._rays = ray_field(self.camera)
        return self._rays

    def render(
        self,
        view: FloorView,
        *,
        laser: LaserSpec | None,
        objects: tuple[FloorObject, ...] = (),
        jitter_offset: float = 0.0,
    ) -> FloorRender:
        """Cast all rays of one frame; ``objects`` in W metres; ``jitter_offset`` in [0, 1) varies the time jitter."""
        rays = self.rays
        height, width = self.camera.height, self.camera.width
        code_sums = np.empty((height, width), dtype=np.float32)
        M = view.homography().astype(np.float32)
        near_objects = _objects_near(objects, view)
        laser_parts: list[tuple[np.ndarray, np.ndarray]] = []
        for r0 in range(0, height, _TILE_ROWS):
            r1 = min(height, r0 + _TILE_ROWS)
            pixels = self._tile_pixels(rays, M, view, r0, r1, jitter_offset)
            lit = self._shade_tile(pixels, view, laser, near_objects, code_sums[r0:r1].reshape(-1))
            if lit is not None:
                laser_parts.append((lit[0] + r0 * width, lit[1]))
        if laser_parts:
            laser_index = np.concatenate([p[0] for p in laser_parts])
            laser_light = np.concatenate([p[1] for p in laser_parts])
        else:
            laser_index, laser_light = np.zeros(0, np.int64), np.zeros((0, 4), np.float32)
        return FloorRender(code_sums, laser_index, laser_light)

    # ------------------------------------------------------------ per tile
    def _tile_pixels(
        self, rays: RayField, M: np.ndarray, view: FloorView, r0: int, r1: int, jitter_offset: float
    ) -> _Pixels:
        """Exact floor points of the tile's pixel centres, their Jacobians and velocities."""
        height = rays.rays.shape[1]
        h0, h1 = max(0, r0 - 1), min(height, r1 + 1)
        dx, dy, dz = rays.rays[0, h0:h1], rays.rays[1, h0:h1], rays.rays[2, h0:h1]
        w = M[2, 0] * dx + M[2, 1] * dy + M[2, 2] * dz
        missed = w < _W_MIN
        np.maximum(w, np.float32(_W_MIN), out=w)
        inv_w = np.float32(1.0) / w
        (x_lo, x_hi), (y_lo, y_hi) = self.shader.coordinate_range
        X = (M[0, 0] * dx + M[0, 1] * dy + M[0, 2] * dz) * inv_w
        Y = (M[1, 0] * dx + M[1, 1] * dy + M[1, 2] * dz) * inv_w
        if view.mat is not None:
            # The ray's horizontal run per unit of descent, (R d)_xy / (-(R d)_z): moves the cut with
            # z = 0 onto the mat (``mat.py``); before the Jacobians, so they include the slope.
            R = view.R_world_camera.astype(np.float32)
            run_x = (R[0, 0] * dx + R[0, 1] * dy + R[0, 2] * dz) * inv_w
            run_y = (R[1, 0] * dx + R[1, 1] * dy + R[1, 2] * dz) * inv_w
            run_x[missed] = 0.0
            run_y[missed] = 0.0
            view.mat.intersect(X, Y, run_x, run_y)
        X[missed] = x_lo
        Y[missed] = y_lo
        for field, lo, hi in ((X, x_lo, x_hi), (Y, y_lo, y_hi)):
            np.maximum(field, np.float32(lo), out=field)
            np.minimum(field, np.float32(hi), out=field)
        core = slice(r0 - h0, r0 - h0 + (r1 - r0))
        Jxv, Jyv = _rows_gradient(X, core), _rows_gradient(Y, core)
        X, Y = X[core], Y[core]
        Jxu, Jyu = _columns_gradient(X), _columns_gradient(Y)
        for J in (Jxu, Jxv, Jyu, Jyv):
            # Next to a missed ray the difference is meaningless; no pixel spans more than a few squares.
            np.minimum(J, np.float32(4.0), out=J)
            np.maximum(J, np.float32(-4.0), out=J)
        X, Y, Jxu, Jxv, Jyu, Jyv = (
            np.ascontiguousarray(a).reshape(-1) for a in (X, Y, Jxu, Jxv, Jyu, Jyv)
        )
        if self.samples.exposure_s <= 0:
            return _Pixels(X, Y, Jxu, Jxv, Jyu, Jyv)
        vx, vy, omega = view.velocity
        s = view.square_size_m
        rx, ry = view.robot_padded()
        Vx = np.float32(vx / s) - np.float32(omega) * (Y - np.float32(ry))
        Vy = np.float32(vy / s) + np.float32(omega) * (X - np.float32(rx))
        jitter = rays.jitter[r0:r1].reshape(-1) + np.float32(jitter_offset)
        jitter -= np.floor(jitter)
        jitter -= np.float32(0.5)
        jitter *= np.float32(self.samples.stratum_s)
        return _Pixels(X, Y, Jxu, Jxv, Jyu, Jyv, _Motion(Vx, Vy, jitter))

    def _shade_tile(
        self,
        pixels: _Pixels,
        view: FloorView,
        laser: LaserSpec | None,
        objects: tuple[FloorObject, ...],
        out: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Write the tile's code sums into ``out``; returns (local flat index, light) of lit pixels, or None."""
        n = self.samples.count
        ex, ey = self._sample_reach(pixels)
        code, single = self._one_surface(pixels, ex, ey)
        object_masks, lit_mask = self._special(pixels, view, laser, objects, ex, ey)
        for mask in [m for _, m in object_masks] + [lit_mask]:
            if mask is not None:
                single &= ~mask
        np.multiply(code, np.float32(n), out=out)
        if not self.shortcuts:
            single[:] = False
        mixed = np.flatnonzero(~single)
        if mixed.size == 0:
            return None
        lit = np.flatnonzero(lit_mask.take(mixed)) if lit_mask is not None else None
        placed = [(item, np.flatnonzero(mask.take(mixed))) for item, mask in object_masks]
        near_print = self._near_print_edges(pixels, ex, ey, mixed)
        sums, light = self._shade_samples(pixels.take(mixed), view, laser, placed, lit, near_print)
        out[mixed] = sums
        if light is None:
            return None
        return mixed[lit], light

    def _sample_reach(self, pixels: _Pixels) -> tuple[np.ndarray, np.ndarray]:
        """Half extents (x, y; padded squares) of each pixel's sample cloud on the floor, a safe bound."""
        spread = np.float32(self.samples.max_offset_px)
        ex = (np.abs(pixels.Jxu) + np.abs(pixels.Jxv)) * spread
        ey = (np.abs(pixels.Jyu) + np.abs(pixels.Jyv)) * spread
        if pixels.motion is not None:
            half_exposure = np.float32(0.5 * self.samples.exposure_s)
            ex += np.abs(pixels.motion.Vx) * half_exposure
            ey += np.abs(pixels.motion.Vy) * half_exposure
        ex += np.float32(1e-5)
        ey += np.float32(1e-5)
        return ex, ey

    def _near_print_edges(
        self, pixels: _Pixels, ex: np.ndarray, ey: np.ndarray, mixed: np.ndarray
    ) -> np.ndarray | None:
        """Which of the ``mixed`` pixels have samples within the print's margin of a grid line
        (indices into ``mixed``); None without print errors.  Only their samples can change."""
        margin = self.shader.print_margin
        if margin <= 0:
            return None
        X, Y = pixels.X.take(mixed), pixels.Y.take(mixed)
        reach_x = ex.take(mixed) + np.float32(margin)
        reach_y = ey.take(mixed) + np.float32(margin)
        crossing = (np.floor(X - reach_x) != np.floor(X + reach_x)) | (
            np.floor(Y - reach_y) != np.floor(Y + reach_y)
        )
        return np.flatnonzero(crossing)

    def _one_surface(
        self, pixels: _Pixels, ex: np.ndarray, ey: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(code, single): the surface code of pixels whose samples all see one surface, and which those are.

        One plain square, one plain cell of a marker's square, one marker module, or only
        the background beyond the floor's edge: one lookup instead of one per sample.  With
        print errors, a pixel within their margin of a square's edge is not one surface.
        """
        C = np.float32(CELLS_PER_SQUARE)
        margin = self.shader.print_margin
        reach_x, reach_y = (
            (ex, ey) if margin <= 0 else (ex + np.float32(margin), ey + np.float32(margin))
        )
        square_x, square_y = np.floor(pixels.X - reach_x), np.floor(pixels.Y - reach_y)
        single = (square_x == np.floor(pixels.X + reach_x)) & (
            square_y == np.floor(pixels.Y + reach_y)
        )
        code = self.shader.square_codes(square_x.astype(np.int64), square_y.astype(np.int64))
        in_marker_square = np.flatnonzero(single & (code < 0))
        if in_marker_square.size:
            X, Y = pixels.X.take(in_marker_square), pixels.Y.take(in_marker_square)
            mx, my = ex.take(in_marker_square), ey.take(in_marker_square)
            cell_x, cell_y = np.floor((X - mx) * C), np.floor((Y - my) * C)
            same_cell = (cell_x == np.floor((X + mx) * C)) & (cell_y == np.floor((Y + my) * C))
            cell = self.shader.cell_codes(cell_x.astype(np.int64), cell_y.astype(np.int64))
            plain = same_cell & (cell >= 0)
            # Inside a marker: one module under the whole pixel is a single surface too.
            inked = np.flatnonzero(~plain)
            if inked.size:
                cell[inked] = self.shader.marker_pixel_codes(
                    X.take(inked),
                    Y.take(inked),
                    mx.take(inked),
                    my.take(inked),
                    code.take(in_marker_square[inked]),
                )
            code[in_marker_square] = cell
        single &= code >= 0
        # Pixels that see only the background beyond the floor's edge (and rays that miss it).
        (x0, x1), (y0, y1) = self.shader.floor_range
        off_floor = (
            (pixels.X + ex < x0)
            | (pixels.X - ex > x1)
            | (pixels.Y + ey < y0)
            | (pixels.Y - ey > y1)
        )
        code[off_floor] = self.surface.background
        single |= off_floor
        return code, single

    def _special(
        self,
        pixels: _Pixels,
        view: FloorView,
        laser: LaserSpec | None,
        objects: tuple[FloorObject, ...],
        ex: np.ndarray,
        ey: np.ndarray,
    ) -> tuple[list[tuple[FloorObject, np.ndarray]], np.ndarray | None]:
        """Pixels whose samples may touch each object, and pixels the laser may light (bool masks)."""
        s = view.square_size_m
        object_masks = []
        if objects:
            x_lo, x_hi = float(pixels.X.min()), float(pixels.X.max())
            y_lo, y_hi = float(pixels.Y.min()), float(pixels.Y.max())
            reach_max = 2.0 * float(max(ex.max(), ey.max()))
        for item in objects:
            cx, cy = item.centre_m[0] / s + PAD_SQUARES, item.centre_m[1] / s + PAD_SQUARES
            radius = item.radius_m / s
            if not (x_lo - radius - reach_max < cx < x_hi + radius + reach_max) or not (
                y_lo - radius - reach_max < cy < y_hi + radius + reach_max
            ):
                continue  # the tile sees nothing near this object
            reach = np.float32(radius) + ex + ey
            near = (pixels.X - np.float32(cx)) ** 2 + (
                pixels.Y - np.float32(cy)
            ) ** 2 < reach * reach
            if near.any():
                object_masks.append((item, near))
        if laser is None:
            return object_masks, None
        rx, ry = view.robot_padded()
        dx, dy = pixels.X - np.float32(rx), pixels.Y - np.float32(ry)
        reach = (laser.arm_m + laser.reach_m) / s + 0.05
        candidates = np.flatnonzero(dx * dx + dy * dy < np.float32(reach * reach))
        if candidates.size == 0:
            return object_masks, None
        lit = np.zeros(pixels.X.size, dtype=bool)
        c, sn = np.float32(np.cos(view.theta_rad) * s), np.float32(np.sin(view.theta_rad) * s)
        ddx, ddy = dx.take(candidates), dy.take(candidates)
        x_r, y_r = c * ddx + sn * ddy, c * ddy - sn * ddx
        band = np.float32(laser.reach_m) + (ex.take(candidates) + ey.take(candidates)) * np.float32(
            s
        )
        lit[candidates[laser.near_lines(x_r, y_r, band)]] = True
        return object_masks, lit

    def _shade_samples(
        self,
        px: _Pixels,
        view: FloorView,
        laser: LaserSpec | None,
        placed: list[tuple[FloorObject, np.ndarray]],
        lit: np.ndarray | None,
        near_print: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Sample by sample: code sums of the pixels ``px``, and the laser light of those at ``lit``;
        the print's edge errors at the pixels ``near_print`` (None: everywhere)."""
        n = self.samples.count
        object_code = float(self.surface.object)
        sums = np.zeros(px.X.size, dtype=np.float32)
        xs = np.empty_like(sums)
        ys = np.empty_like(sums)
        beam = None
        if laser is not None and lit is not None and lit.size:
            beam = _laser_samples(px, lit, view, laser, self.surface)
        # Per pixel: the sample cloud's centre (with the pixel's time jitter) and its axes.
        columns: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]]
        if px.motion is not None:
            m = px.motion
            columns = [
                (xs, px.X + m.jitter_s * m.Vx, px.Jxu, px.Jxv, m.Vx),
                (ys, px.Y + m.jitter_s * m.Vy, px.Jyu, px.Jyv, m.Vy),
            ]
        else:
            columns = [(xs, px.X, px.Jxu, px.Jxv, None), (ys, px.Y, px.Jyu, px.Jyv, None)]
        for k in range(n):
            du, dv = (float(v) for v in self.samples.offsets_px[k])
            tau = float(self.samples.times_s[k])
            for coord, base, ju, jv, vel in columns:
                # coord = base + du * ju + dv * jv (+ tau * vel), fused by OpenCV
                cv2.addWeighted(ju, du, jv, dv, 0.0, dst=coord)
                if vel is not None and tau != 0.0:
                    cv2.scaleAdd(vel, tau, coord, dst=coord)
                coord += base
            code = self.shader.codes(xs, ys, near_print)
            apply_objects(
                code, xs, ys, placed, square_size_m=view.square_size_m, object_code=object_code
            )
            sums += code
            if beam is not None:
                beam.add(du, dv, code)
        if beam is None:
            return sums, None
        beam.light /= np.float32(n)
        return sums, beam.light


def _columns_gradient(field: np.ndarray) -> np.ndarray:
    """d field / du by central differences, one-sided at the first and last column."""
    out = np.empty_like(field)
    np.subtract(field[:, 2:], field[:, :-2], out=out[:, 1:-1])
    out[:, 1:-1] *= np.float32(0.5)
    out[:, 0] = field[:, 1] - field[:, 0]
    out[:, -1] = field[:, -1] - field[:, -2]
    return out


def _rows_gradient(field: np.ndarray, core: slice) -> np.ndarray:
    """d field / dv for the rows ``core`` of ``field`` (which may hold one halo row above and below).

    Central differences where a row has both neighbours, one-sided at the field's edges.
    """
    rows = field.shape[0]
    if rows == 1:
        return np.zeros_like(field)
    start, stop = core.start, core.stop
    out = np.empty((stop - start, field.shape[1]), dtype=field.dtype)
    a, b = max(start, 1), min(stop, rows - 1)  # the rows with two neighbours
    if b > a:
        np.subtract(field[a + 1 : b + 1], field[a - 1 : b - 1], out=out[a - start : b - start])
        out[a - start : b - start] *= np.float32(0.5)
    if start == 0:
        out[0] = field[1] - field[0]
    if stop == rows:
        out[-1] = field[rows - 1] - field[rows - 2]
    return out


def _objects_near(
    objects: tuple[FloorObject, ...], view: FloorView, *, radius_m: float = 4.0
) -> tuple[FloorObject, ...]:
    rx, ry = view.robot_xy_m
    return tuple(
        o
        for o in objects
        if np.hypot(o.centre_m[0] - rx, o.centre_m[1] - ry) < radius_m + o.radius_m
    )
