"""Headless matplotlib rendering of the AIAUV envs: top view (x-y) and side view (x-z)."""

from __future__ import annotations

import numpy as np


class Renderer:
    """Draws the vehicle, its end-effector, the target and the obstacles.

    ``"rgb_array"`` uses a bare Agg canvas (no display, no OpenGL); ``"human"`` opens a
    pyplot window and updates it.

    Args:
        human: Show a window instead of only returning frames.
        size: Figure size [inch]; frames are ``size * dpi`` pixels.
        dpi: Dots per inch.
    """

    def __init__(self, human: bool = False, size: tuple[float, float] = (8.0, 4.0), dpi: int = 80):
        if human:
            import matplotlib.pyplot as plt

            plt.ion()
            self.fig = plt.figure(figsize=size, dpi=dpi)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=size, dpi=dpi)
            FigureCanvasAgg(self.fig)
        self.human = human
        self.axes = self.fig.subplots(1, 2)

    def draw(
        self,
        link_poses: np.ndarray,
        ee_position: np.ndarray,
        target: np.ndarray,
        obstacles: list[tuple[np.ndarray, float]],
        t: float,
    ) -> np.ndarray:
        """Draw one frame; returns it as an RGB array of shape (H, W, 3), uint8."""
        pts = np.vstack([link_poses[:, :3, 3], ee_position])
        centre = pts.mean(axis=0)
        for ax, (i, j), label in zip(
            self.axes, [(0, 1), (0, 2)], ["top (x-y)", "side (x-z)"], strict=True
        ):
            ax.clear()
            ax.plot(pts[:, i], pts[:, j], "-o", color="tab:blue", lw=3, ms=3)
            ax.plot(*ee_position[[i, j]], "o", color="tab:orange", ms=6)
            ax.plot(*target[[i, j]], "x", color="tab:green", ms=10, mew=2)
            for c, r in obstacles:
                ax.add_patch(_circle(c[[i, j]], r))
            ax.set_xlim(centre[i] - 2.0, centre[i] + 2.0)
            ax.set_ylim(centre[j] - 2.0, centre[j] + 2.0)
            ax.set_aspect("equal")
            ax.set_title(f"{label}, t = {t:.1f} s", fontsize=9)
        self.fig.canvas.draw()
        frame = np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            import matplotlib.pyplot as plt

            plt.pause(0.001)
        return frame

    def close(self) -> None:
        """Release the figure."""
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)


def _circle(centre: np.ndarray, radius: float):
    from matplotlib.patches import Circle

    return Circle(tuple(centre), radius, color="tab:red", alpha=0.4)
