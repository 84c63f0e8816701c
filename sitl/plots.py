"""Figures matching the paper's Figs. 2-6 (u, q, r tracking, tracking errors, control actions) and fig. 7 (the
actual actuator increments per tick against the rate and increment limits). Every title names the run kind
(in-process or processes, noise) so a figure cannot be mistaken for another run's."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from autopilot.control.base import Limits
from sitl.log import RunLog

_STYLE = {"lpv-mpc": ("tab:blue", "-"), "pid": ("tab:red", "--")}
_LABEL = {"lpv-mpc": "LPV-MPC", "pid": "PID"}


def _style(name: str) -> tuple[str, str]:
    return _STYLE.get(name, ("tab:green", "-."))


def write_figures(
    runs: dict[str, RunLog],
    out_dir: Path,
    kind: str = "",
    limits: Limits | None = None,
    fin_rate_rad_s: float | None = None,
) -> list[Path]:
    """Write fig2_u.png ... fig7_increments.png for one or more runs of the same scenario (same axes).

    ``kind``: the run kind for the titles (e.g. "in-process, no noise"); ``limits``: the controller's input and
    increment limits, drawn on figs. 6 and 7; ``fin_rate_rad_s``: the actuators' slew limit, drawn on fig. 7.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    first = next(iter(runs.values()))
    paths: list[Path] = []
    suffix = f" ({kind})" if kind else ""
    tracked = [
        ("fig2_u.png", 0, 0, 1.0, "forward speed u", "m/s"),
        ("fig3_q.png", 4, 1, 180 / np.pi, "pitch rate q", "deg/s"),
        ("fig4_r.png", 5, 2, 180 / np.pi, "yaw rate r", "deg/s"),
    ]
    for fname, si, ri, k, name_, unit in tracked:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        ax.plot(first.t, first.refs[:, ri] * k, color="black", lw=1.0, label="reference")
        for name, log in runs.items():
            c, ls = _style(name)
            ax.plot(log.t, log.states[:, si] * k, color=c, ls=ls, lw=1.2, label=_LABEL.get(name, name))
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{name_} ({unit})")
        ax.set_title(f"{name_}{suffix}")
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
        paths.append(_save(fig, out_dir / fname))

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for (_, si, ri, k, name_, unit), ax in zip(tracked, axes, strict=True):
        for name, log in runs.items():
            c, ls = _style(name)
            ax.plot(
                log.t, (log.refs[:, ri] - log.states[:, si]) * k, color=c, ls=ls, lw=1.0, label=_LABEL.get(name, name)
            )
        ax.set_ylabel(f"error {name_.split()[-1]} ({unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"tracking errors, reference - true{suffix}")
    paths.append(_save(fig, out_dir / "fig5_errors.png"))

    inputs = [("stern plane", "deg", 180 / np.pi), ("rudder", "deg", 180 / np.pi), ("thrust", "N", 1.0)]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for i, ((label, unit, k), ax) in enumerate(zip(inputs, axes, strict=True)):
        for name, log in runs.items():
            c, ls = _style(name)
            tag = _LABEL.get(name, name)
            ax.plot(log.t, log.actual[:, i] * k, color=c, ls=ls, lw=1.0, label=f"{tag} actual")
            ax.plot(log.t, log.inputs[:, i] * k, color=c, ls=":", lw=0.8, alpha=0.7, label=f"{tag} commanded")
        if limits is not None:
            for v in (limits.u_min[i], limits.u_max[i]):
                ax.axhline(v * k, color="grey", lw=0.8, ls="--")
        ax.set_ylabel(f"{label} ({unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="small", ncol=2)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"control actions, actual and commanded, limits dashed{suffix}")
    paths.append(_save(fig, out_dir / "fig6_controls.png"))

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for i, ((label, unit, k), ax) in enumerate(zip(inputs, axes, strict=True)):
        for name, log in runs.items():
            c, ls = _style(name)
            start = log.u_initial if log.actual_initial is None else log.actual_initial
            du = np.diff(np.vstack([start[None, :], log.actual[: log.k]]), axis=0)
            ax.plot(log.t[: log.k], du[:, i] * k, color=c, ls=ls, lw=0.8, label=_LABEL.get(name, name))
        bounds = []
        if limits is not None:
            bounds.append((limits.du_max[i], "grey", "controller increment limit"))
        if fin_rate_rad_s is not None and i < 2:
            bounds.append((fin_rate_rad_s * first.dt_s, "black", "actuator slew x T_s"))
        for b, colour, what in bounds:
            ax.axhline(b * k, color=colour, lw=0.8, ls="--", label=what)
            ax.axhline(-b * k, color=colour, lw=0.8, ls="--")
        ax.set_ylabel(f"d {label} ({unit}/tick)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"actual actuator increments per tick{suffix}")
    paths.append(_save(fig, out_dir / "fig7_increments.png"))
    return paths


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
