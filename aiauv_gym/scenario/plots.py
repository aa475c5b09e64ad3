"""Figures of the scenario, like the thesis's Figures 5.1 and 5.2 (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from aiauv_gym.scenario.config import ScenarioConfig  # noqa: E402
from aiauv_gym.scenario.runner import ScenarioLog  # noqa: E402

_COLORS = {"hierarchical": "tab:blue", "n_task": "tab:orange", "decoupled": "tab:green"}


def _sphere(ax, center, radius) -> None:
    u, v = np.mgrid[0 : 2 * np.pi : 30j, 0 : np.pi : 15j]
    ax.plot_surface(
        center[0] + radius * np.cos(u) * np.sin(v),
        center[1] + radius * np.sin(u) * np.sin(v),
        center[2] + radius * np.cos(v),
        color="tab:red",
        alpha=0.3,
        linewidth=0,
    )


def plot_path_3d(log: ScenarioLog, cfg: ScenarioConfig, path: Path) -> Path:
    """3-D North-West-Up path of end-effector, base and set-points, with the obstacle."""
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*log.ee_position.T, label="end-effector", color="tab:blue")
    ax.plot(*log.x[:, :3].T, label="base", color="tab:green")
    sps = np.unique(log.setpoint_position, axis=0)
    ax.scatter(*sps.T, color="k", marker="x", s=50, label="set-points")
    for c, r in cfg.obstacle_list:
        _sphere(ax, c, r)
    ax.set_xlabel("North [m]")
    ax.set_ylabel("West [m]")
    ax.set_zlabel("Up [m]")
    ax.set_title(f"Paths ({log.controller})")
    ax.legend(loc="upper left")
    _equal_axes(ax, np.vstack([log.ee_position, log.x[:, :3], sps]))
    return _save(fig, path)


def _equal_axes(ax, points: np.ndarray) -> None:
    """Same scale on all three axes (a sphere looks like one); z at least 1/4 of x-y."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = np.maximum(hi - lo, 1e-3) * 1.1
    span[2] = max(span[2], 0.25 * max(span[0], span[1]))
    mid = 0.5 * (lo + hi)
    for setter, c, w in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, span, strict=True):
        setter(c - w / 2, c + w / 2)
    ax.set_box_aspect(tuple(span))


def plot_overview(log: ScenarioLog, cfg: ScenarioConfig, path: Path) -> Path:
    """Barriers, joints, attitude and positions over time (like Figs. 5.1-5.2)."""
    t = log.t
    fig, axes = plt.subplots(3, 2, figsize=(13, 11), sharex=True)
    names = log.barrier_names
    ax = axes[0, 0]
    if "actuation_index" in names:
        i = names.index("actuation_index")
        sigma = log.barriers[:, i] + cfg.sigma_min
        ax.plot(t, sigma, label=r"$\sigma_b = \det(BB^T)$")
        ax.axhline(cfg.sigma_min, color="r", ls="--", label=r"$\sigma_{b,\min}$")
        k = int(np.argmin(sigma))
        ax.plot(t[k], sigma[k], "ko", label=f"min {sigma[k]:.3f}")
    ax.set_ylabel("actuation index")
    ax.legend()
    ax = axes[0, 1]
    obst = [i for i, n in enumerate(names) if n.startswith("obstacle")]
    for j, i in enumerate(obst):
        c, r = cfg.obstacle_list[j]
        dist = log.barriers[:, i] + r + cfg.obstacle_margin
        ax.plot(t, dist, label=f"distance to {names[i]}")
        k = int(np.argmin(dist))
        ax.plot(t[k], dist[k], "ko", label=f"min {dist[k]:.3f} m")
        ax.axhline(r + cfg.obstacle_margin, color="r", ls="--", label=r"$\sigma_{a,\min}$")
    ax.set_ylabel("[m]")
    ax.legend()
    ax = axes[1, 0]
    n = (log.x.shape[1] - 13) // 2
    ax.plot(t, np.rad2deg(log.x[:, 7 : 7 + n]))
    for lo, hi in np.unique(np.rad2deg(log.joint_limits), axis=0):
        ax.axhline(lo, color="r", ls="--")
        ax.axhline(hi, color="r", ls="--")
    ax.set_ylabel("joint angles [deg]")
    ax = axes[1, 1]
    for c, lab in enumerate(["eta", "eps1", "eps2", "eps3"]):
        line = ax.plot(t, log.ee_quaternion[:, c], label=lab)[0]
        ax.plot(t, log.setpoint_quaternion[:, c], ls=":", color=line.get_color())
    ax.set_ylabel("EE quaternion (dotted: set-point)")
    ax.legend(ncol=4)
    for c, lab in enumerate("NWU"):
        line = axes[2, 0].plot(t, log.ee_position[:, c], label=f"{lab}")[0]
        axes[2, 0].plot(t, log.ref_position[:, c], ls="--", lw=1.0, color=line.get_color())
        axes[2, 0].plot(t, log.setpoint_position[:, c], ls=":", color=line.get_color())
        line = axes[2, 1].plot(t, log.x[:, c], label=f"{lab}")[0]
        axes[2, 1].axhline(log.base_target[c], ls=":", color=line.get_color())
    axes[2, 0].set_ylabel("EE position [m]\n(dashed: $p_d(t)$, dotted: set-point)")
    axes[2, 1].set_ylabel("base position [m] (dotted: set-point)")
    for ax in axes[2]:
        ax.set_xlabel("t [s]")
        ax.legend(ncol=3)
    fig.suptitle(f"Thesis scenario, {log.controller} controller")
    fig.tight_layout()
    return _save(fig, path)


def plot_inputs(log: ScenarioLog, path: Path) -> Path:
    """Thruster forces and joint torques over time (like the thesis's input figures)."""
    n = (log.x.shape[1] - 13) // 2
    p = log.u.shape[1] - n
    fig, axes = plt.subplots(3, 1, figsize=(13, 9), sharex=True)
    for i in range(p):
        axes[0].plot(log.t, log.u[:, i], lw=0.8, label=f"$u_{{t,{i + 1}}}$")
    axes[0].set_ylabel("thruster forces [N]")
    axes[0].legend(ncol=p, fontsize=8, loc="upper right")
    for j in range(n):
        axes[1].plot(log.t, log.u[:, p + j], lw=0.8, label=f"$\\tau_{j + 1}$")
    axes[1].set_ylabel("joint torques [N m]")
    axes[1].legend(ncol=n, fontsize=8, loc="upper right")
    axes[2].plot(log.t, log.internal_force, lw=0.8, color="k")
    axes[2].set_ylabel("internal force $\\|N^T u\\|$\n(null space of $B$) [N]")
    axes[2].set_xlabel("t [s]")
    fig.suptitle(f"Control inputs, {log.controller} controller")
    fig.tight_layout()
    return _save(fig, path)


def plot_comparison(logs: dict[str, ScenarioLog], path: Path, t_from: float = 350.0) -> Path:
    """Side by side for t >= t_from: end-effector and base errors of each controller."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for name, log in logs.items():
        mask = log.t >= t_from
        if not mask.any():
            continue
        ee = np.linalg.norm(log.ee_position - log.setpoint_position, axis=1)[mask]
        trk = np.linalg.norm(log.ee_position - log.ref_position, axis=1)[mask]
        base = np.linalg.norm(log.x[:, :3] - log.base_target, axis=1)[mask]
        color = _COLORS.get(name)
        axes[0].semilogy(
            log.t[mask], np.maximum(ee, 1e-6), label=f"{name}: to set-point", color=color
        )
        axes[0].semilogy(
            log.t[mask],
            np.maximum(trk, 1e-6),
            ls="--",
            color=color,
            label=f"{name}: to reference $p_d(t)$",
        )
        axes[1].plot(log.t[mask], base, label=name, color=color)
    axes[0].axhline(1e-3, color="k", ls=":", label="1 mm")
    axes[0].set_ylabel("EE position error [m]")
    axes[1].set_ylabel("base position error [m]")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.legend()
    fig.suptitle(f"Incompatible tasks (t >= {t_from:.0f} s): strict vs soft priority")
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
