"""Headless matplotlib rendering of the AIAUV envs: top view (x-y) and side view (x-z).

The axes are centred on the vehicle (the mean of its link origins and end-effector),
so they never change: the figure with its axes, ticks and labels is drawn once, and a
frame restores that background and draws only the moving artists (matplotlib
blitting). That makes an ``rgb_array`` frame about 10x cheaper than redrawing the
figure (``benchmarks/bench_render.py``, ``docs/benchmarks.md``).
"""

from __future__ import annotations

import numpy as np

HALF_WIDTH = 2.0
"""Half the side of each view [m], around the vehicle's centre."""
VIEWS = (((0, 1), "top (x-y)", ("x", "y")), ((0, 2), "side (x-z)", ("x", "z")))
"""(world axes, title, axis names) of the two views."""


class Renderer:
    """Draws the vehicle, its end-effector, the target and the obstacles.

    ``"rgb_array"`` uses a bare Agg canvas (no display, no OpenGL); ``"human"`` opens a
    pyplot window and updates it. Both show positions relative to the vehicle's centre
    [m] (its world coordinates are in the title line), in a fixed +-2 m window.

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
        self._body, self._ee, self._target, self._circles = [], [], [], []
        for ax, (_, label, (a, b)) in zip(self.axes, VIEWS, strict=True):
            ax.set_xlim(-HALF_WIDTH, HALF_WIDTH)
            ax.set_ylim(-HALF_WIDTH, HALF_WIDTH)
            ax.set_aspect("equal")
            ax.set_title(label, fontsize=9)
            ax.set_xlabel(f"{a} - {a}_c [m]", fontsize=8)
            ax.set_ylabel(f"{b} - {b}_c [m]", fontsize=8)
            ax.tick_params(labelsize=7)
            (body,) = ax.plot([], [], "-o", color="tab:blue", lw=3, ms=3)
            (ee,) = ax.plot([], [], "o", color="tab:orange", ms=6)
            (target,) = ax.plot([], [], "x", color="tab:green", ms=10, mew=2)
            self._body.append(body)
            self._ee.append(ee)
            self._target.append(target)
            self._circles.append([])
        self._text = self.fig.text(0.5, 0.01, "", ha="center", va="bottom", fontsize=9)
        self._background = None

    def _moving(self) -> list:
        """Every artist that changes from frame to frame."""
        out = [self._text]
        for k in range(len(self.axes)):
            out += [self._body[k], self._ee[k], self._target[k], *self._circles[k]]
        return out

    def _set_obstacles(self, obstacles: list[tuple[np.ndarray, float]], centre: np.ndarray):
        """Move (and add, or hide, as the count changes) the obstacle circles."""
        from matplotlib.patches import Circle

        for ax, circles, ((i, j), _, _) in zip(self.axes, self._circles, VIEWS, strict=True):
            while len(circles) < len(obstacles):
                circle = ax.add_patch(Circle((0.0, 0.0), 1.0, color="tab:red", alpha=0.4))
                circle.set_animated(not self.human)
                circles.append(circle)
            for k, circle in enumerate(circles):
                circle.set_visible(k < len(obstacles))
                if k < len(obstacles):
                    c, r = obstacles[k]
                    circle.set_center((float(c[i] - centre[i]), float(c[j] - centre[j])))
                    circle.set_radius(float(r))

    def draw(
        self,
        link_poses: np.ndarray,
        ee_position: np.ndarray,
        target: np.ndarray,
        obstacles: list[tuple[np.ndarray, float]],
        t: float,
    ) -> np.ndarray:
        """Draw one frame; returns it as an RGB array of shape (H, W, 3), uint8.

        Args:
            link_poses: Link poses in the world frame, shape (n_links, 4, 4) [m].
            ee_position: End-effector position in the world frame, shape (3,) [m].
            target: Target position in the world frame, shape (3,) [m].
            obstacles: (centre in the world frame (3,) [m], radius [m]) pairs.
            t: Simulated time [s].
        """
        pts = np.vstack([link_poses[:, :3, 3], ee_position])
        centre = pts.mean(axis=0)
        rel, ee, tg = pts - centre, ee_position - centre, target - centre
        for k, ((i, j), _, _) in enumerate(VIEWS):
            self._body[k].set_data(rel[:, i], rel[:, j])
            self._ee[k].set_data([ee[i]], [ee[j]])
            self._target[k].set_data([tg[i]], [tg[j]])
        self._set_obstacles(obstacles, centre)
        self._text.set_text(
            f"t = {t:.1f} s, vehicle centre (x, y, z) = "
            f"({centre[0]:.2f}, {centre[1]:.2f}, {centre[2]:.2f}) m"
        )
        canvas = self.fig.canvas
        if self.human:
            canvas.draw()
            frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
            import matplotlib.pyplot as plt

            plt.pause(0.001)
            return frame
        if self._background is None:
            for artist in self._moving():
                artist.set_animated(True)
            canvas.draw()  # the static part: axes, ticks, labels, titles
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self._background)
        for artist in self._moving():
            if artist.get_visible():
                self.fig.draw_artist(artist)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        """Release the figure."""
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
