"""The paper's result figures: errors over time and CDFs of absolute errors (its Fig. 6).

matplotlib is imported lazily (Agg backend) so the library stays light for
callers that never plot.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from groundgazer.metrics import FrameErrors

AXES = (
    ("e_x_m", "x", "mm", 1000.0),
    ("e_y_m", "y", "mm", 1000.0),
    ("e_theta_deg", "θ", "deg", 1.0),
)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def errors_figure(errors: FrameErrors):
    """Error over time, one panel per axis."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True, constrained_layout=True)
    for ax, (field, label, unit, scale) in zip(axes, AXES, strict=True):
        values = getattr(errors, field) * scale
        ax.plot(errors.t, values, ".", markersize=3, color="#1f5fa8")
        ax.axhline(0.0, color="0.6", linewidth=0.8)
        ax.set_ylabel(f"e_{label} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title("Errors")
    return fig


def cdf_figure(errors: FrameErrors):
    """CDFs of the absolute errors: position (x, y) in mm and heading in degrees."""
    plt = _pyplot()
    fig, (ax_pos, ax_theta) = plt.subplots(1, 2, figsize=(8, 3.4), constrained_layout=True)
    for field, label, unit, scale in AXES:
        values = np.sort(
            np.abs(getattr(errors, field)[np.isfinite(getattr(errors, field))]) * scale
        )
        ax = ax_theta if unit == "deg" else ax_pos
        if values.size:
            ax.step(
                values,
                np.arange(1, values.size + 1) / values.size,
                where="post",
                label=f"|e_{label}|",
            )
        ax.set_xlabel(f"absolute error [{unit}]")
    for ax in (ax_pos, ax_theta):
        ax.set_ylabel("CDF")
        ax.set_ylim(0, 1.01)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right")
    fig.suptitle("Cumulative distribution of absolute errors")
    return fig


def _png_bytes(fig) -> bytes:
    plt = _pyplot()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return buffer.getvalue()


def errors_png_bytes(errors: FrameErrors) -> bytes:
    return _png_bytes(errors_figure(errors))


def cdf_png_bytes(errors: FrameErrors) -> bytes:
    return _png_bytes(cdf_figure(errors))


def save_error_figures(errors: FrameErrors, out_png: str | Path) -> list[Path]:
    """Write ``OUT.png`` (errors over time) and ``OUT-cdf.png`` (CDFs); returns the paths."""
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    cdf_path = out.with_name(out.stem + "-cdf" + (out.suffix or ".png"))
    out.write_bytes(errors_png_bytes(errors))
    cdf_path.write_bytes(cdf_png_bytes(errors))
    return [out, cdf_path]
