"""Figures matching the paper's Figs. 2-6: u, q, r tracking, tracking errors, control actions."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt
import numpy as np

from sitl.log import RunLog

_STYLE = {"lpv-mpc": ("tab:blue", "-"), "pid": ("tab:red", "--")}
_LABEL = {"lpv-mpc": "LPV-MPC", "pid": "PID"}


def _style(name: str) -> tuple[str, str]:
    return _STYLE.get(name, ("tab:green", "-."))


def write_figures(runs: dict[str, RunLog], out_dir: Path) -> list[Path]:
    """Write fig2_u.png ... fig6_controls.png for one or more runs of the same scenario (same axes)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    first = next(iter(runs.values()))
    paths: list[Path] = []
    tracked = [
        ("fig2_u.png", 0, 0, 1.0, "forward speed u (m/s)"),
        ("fig3_q.png", 4, 1, 180 / np.pi, "pitch rate q (deg/s)"),
        ("fig4_r.png", 5, 2, 180 / np.pi, "yaw rate r (deg/s)"),
    ]
    for fname, si, ri, k, label in tracked:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        ax.plot(first.t, first.refs[:, ri] * k, color="black", lw=1.0, label="reference")
        for name, log in runs.items():
            c, ls = _style(name)
            ax.plot(log.t, log.states[:, si] * k, color=c, ls=ls, lw=1.2, label=_LABEL.get(name, name))
        ax.set_xlabel("time (s)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
        fig.tight_layout()
        fig.savefig(out_dir / fname, dpi=110)
        plt.close(fig)
        paths.append(out_dir / fname)

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for (_, si, ri, k, label), ax in zip(tracked, axes, strict=True):
        for name, log in runs.items():
            c, ls = _style(name)
            ax.plot(
                log.t, (log.refs[:, ri] - log.states[:, si]) * k, color=c, ls=ls, lw=1.0, label=_LABEL.get(name, name)
            )
        ax.set_ylabel("error " + label.split(" (")[0].split()[-1])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("tracking errors")
    fig.tight_layout()
    fig.savefig(out_dir / "fig5_errors.png", dpi=110)
    plt.close(fig)
    paths.append(out_dir / "fig5_errors.png")

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    names = [("stern plane (deg)", 180 / np.pi), ("rudder (deg)", 180 / np.pi), ("thrust (N)", 1.0)]
    for i, ((label, k), ax) in enumerate(zip(names, axes, strict=True)):
        for name, log in runs.items():
            c, ls = _style(name)
            ax.plot(log.t, log.inputs[:, i] * k, color=c, ls=ls, lw=1.0, label=_LABEL.get(name, name))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("control actions")
    fig.tight_layout()
    fig.savefig(out_dir / "fig6_controls.png", dpi=110)
    plt.close(fig)
    paths.append(out_dir / "fig6_controls.png")
    return paths
