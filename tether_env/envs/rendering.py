"""A 2-D view of the tether system for ``render()``: Mars' limb and atmosphere, the orbiter, the tether,
the probe with its plate, and a trace of the altitude error. Drawn with matplotlib's Agg canvas, so it
works headless; ``human`` mode also shows the frame in a window when a GUI backend is available."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from tether_env.physics import core

WIDTH_PX, HEIGHT_PX = 640, 480
_DPI = 80
# The probe is metres across in a scene hundreds of kilometres wide: draw it this many times larger.
_PROBE_GLYPH_KM = 14.0


class TetherRenderer:
    """Draws frames of (height, width, 3) uint8."""

    def __init__(self, human: bool = False, fps: int = 30) -> None:
        self.human = human
        self.fps = fps
        self.fig = Figure(figsize=(WIDTH_PX / _DPI, HEIGHT_PX / _DPI), dpi=_DPI, facecolor="#05070f")
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0))
        self.trace_ax = self.fig.add_axes((0.07, 0.66, 0.36, 0.28))
        self._window = None
        self._static_drawn = False

    def _draw_static(self, view: dict[str, Any]) -> None:
        ax = self.ax
        ax.set_facecolor("#05070f")
        r_planet = view["R_planet_m"] / 1e3
        # The scene is drawn in the probe's LVLH frame: along-track to the right, radial up, in km.
        a = np.linspace(-0.2, 0.2, 400)
        # Atmosphere: bands whose opacity follows the exponential density profile.
        for h in np.arange(150.0, 0.0, -5.0):
            alpha = 0.85 * np.exp(-h / (view["H_m"] / 1e3) / 2.5)
            ax.fill(
                np.concatenate([(r_planet + h) * np.sin(a), [0.0]]),
                np.concatenate([(r_planet + h) * np.cos(a), [0.0]]),
                color=(0.85, 0.45, 0.25, alpha),
                lw=0,
            )
        ax.fill(
            np.concatenate([r_planet * np.sin(a), [0.0]]),
            np.concatenate([r_planet * np.cos(a), [0.0]]),
            color="#8a3b1c",
            lw=0,
        )
        ax.annotate(
            "", xy=(80, r_planet + 345), xytext=(0, r_planet + 345), arrowprops={"arrowstyle": "->", "color": "white"}
        )
        ax.text(90, r_planet + 342, "flight", color="white", fontsize=9, va="center")
        (self.tether_line,) = ax.plot([], [], color="#d0d0d0", lw=1.5)
        (self.orbiter_dot,) = ax.plot([], [], "s", color="#7fc8ff", ms=9)
        (self.plate_line,) = ax.plot([], [], color="#ffe08a", lw=4, solid_capstyle="butt")
        (self.probe_dot,) = ax.plot([], [], "o", color="#ffffff", ms=7)
        self.label = ax.text(
            0.98, 0.97, "", transform=ax.transAxes, ha="right", va="top", color="white", fontsize=9, family="monospace"
        )
        ax.set_xlim(-150, 330)
        ax.set_ylim(r_planet - 10, r_planet + 350)
        ax.set_aspect("equal")
        ax.axis("off")
        t = self.trace_ax
        t.set_facecolor((0, 0, 0, 0.4))
        t.tick_params(colors="white", labelsize=7)
        for spine in t.spines.values():
            spine.set_color("white")
        t.set_title("altitude error (km)", color="white", fontsize=8)
        t.axhspan(-1, 1, color="#3c8d3c", alpha=0.35)
        (self.trace_line,) = t.plot([], [], color="#ffb347", lw=1.2)
        self._static_drawn = True

    def draw(self, view: dict[str, Any]) -> NDArray[np.uint8]:
        if not self._static_drawn:
            self._draw_static(view)
        pos = view["positions_m"] / 1e3
        probe, attach, orbiter = pos[core.PT_P], pos[core.PT_A], pos[core.PT_O]
        # LVLH (radial, along) -> screen (along, radial)
        self.tether_line.set_data([attach[1], orbiter[1]], [attach[0], orbiter[0]])
        self.orbiter_dot.set_data([orbiter[1]], [orbiter[0]])
        th = view["theta_p"]
        e_cp = np.array([np.sin(th), -np.cos(th)])  # c.m. -> c.p., (radial, along)
        tail = probe + _PROBE_GLYPH_KM * 2.0 * e_cp
        nose = probe - _PROBE_GLYPH_KM * 0.4 * e_cp
        self.plate_line.set_data([nose[1], tail[1]], [nose[0], tail[0]])
        self.probe_dot.set_data([probe[1]], [probe[0]])
        self.label.set_text(
            f"t = {view['time_s']:7.1f} s\nlambda = {view['lambda']:+.3f}\n"
            f"dh = {view['altitude_error_km']:+7.2f} km\nT = {view['tension_N']:7.1f} N"
        )
        hist = np.asarray(view["history"])
        self.trace_line.set_data(hist[:, 0], hist[:, 1])
        # The history holds the episode's last steps (a ring buffer): the trace starts at its first point.
        self.trace_ax.set_xlim(hist[0, 0], max(hist[-1, 0], hist[0, 0] + 10.0))
        span = max(2.0, float(np.max(np.abs(hist[:, 1]))) * 1.1)
        self.trace_ax.set_ylim(-span, span)
        self.canvas.draw()
        frame = np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            self._show(frame)
        return frame

    def _show(self, frame: NDArray[np.uint8]) -> None:
        import matplotlib.pyplot as plt

        if plt.get_backend().lower() == "agg":
            return  # headless: nothing to show, the frame is still drawn
        if self._window is None:
            fig = plt.figure("AtmoTether-v0", figsize=(WIDTH_PX / _DPI, HEIGHT_PX / _DPI))
            self._window = (fig, fig.add_axes((0, 0, 1, 1)).imshow(frame))
            fig.axes[0].axis("off")
        self._window[1].set_data(frame)
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None
