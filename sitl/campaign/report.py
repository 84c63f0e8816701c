"""The summary (RMSE percentiles, stable share, worst cases), its printed table and the figures."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.model.state import Q, R, U
from sitl.campaign.runs import jobs_of, simulate
from sitl.campaign.spec import CampaignSpec

_CHANNELS = (("u", "m/s", 1.0), ("q", "deg/s", 180.0 / math.pi), ("r", "deg/s", 180.0 / math.pi))


_PCTS = (5, 25, 50, 75, 95)


def summarize(spec: CampaignSpec, cols: dict[str, np.ndarray], worst_n: int = 3) -> dict[str, Any]:
    out: dict[str, Any] = {"campaign": spec.name, "seed": spec.seed, "runs": spec.runs, "controllers": {}}
    s = spec.stability
    bounds = {"u": s.rmse_u_max_m_s, "q": s.rmse_q_max_deg_s, "r": s.rmse_r_max_deg_s}
    for c in spec.controllers:
        sel = cols["controller"] == c
        stable = cols["s.stable"][sel]
        entry: dict[str, Any] = {
            "n": int(sel.sum()),
            "stable": int(stable.sum()),
            "stable_share": float(stable.mean()) if sel.any() else math.nan,
            "failure_rate": float(1.0 - stable.mean()) if sel.any() else math.nan,
            "rmse": {},
        }
        score = np.zeros(int(sel.sum()))
        for ch, unit, k in _CHANNELS:
            col = f"m.channels.{ch}.rmse"
            v = cols[col][sel] * k if col in cols else np.full(int(sel.sum()), math.nan)
            fin = v[np.isfinite(v)]
            entry["rmse"][f"{ch}_{unit.replace('/', '_')}"] = {
                **{f"p{p}": float(np.percentile(fin, p)) if fin.size else math.nan for p in _PCTS},
                "max": float(fin.max()) if fin.size else math.nan,
            }
            score += np.where(np.isfinite(v), v / bounds[ch], math.inf)
        # Worst: failed runs first, then by the sum of RMSEs relative to their bounds.
        order = np.lexsort((-score, stable))[:worst_n]
        idx = np.flatnonzero(sel)[order]
        entry["worst"] = [
            {
                "run_index": int(cols["run_index"][i]),
                "scenario": str(cols["scenario"][i]),
                "stable": bool(cols["s.stable"][i]),
                "reason": str(cols["s.reason"][i]),
                "score": float(score[j]),
                "rmse_u_m_s": _get(cols, "m.channels.u.rmse", i),
                "rmse_q_deg_s": math.degrees(_get(cols, "m.channels.q.rmse", i)),
                "rmse_r_deg_s": math.degrees(_get(cols, "m.channels.r.rmse", i)),
                "current_speed_m_s": _get(cols, "p.current_speed_m_s", i),
                "reproduce": f"seed {spec.seed}, run index {int(cols['run_index'][i])}",
            }
            for j, i in zip(order, idx, strict=True)
        ]
        out["controllers"][c] = entry
    return out


def _get(cols: dict[str, np.ndarray], name: str, i: int) -> float:
    return float(cols[name][i]) if name in cols else math.nan


def format_summary(summary: dict[str, Any]) -> str:
    head = f"{'controller':<10} {'stable':>9} {'channel':<11} " + " ".join(f"{'p' + str(p):>8}" for p in _PCTS)
    lines = [head + f" {'max':>8}", "-" * (len(head) + 9)]
    for c, e in summary["controllers"].items():
        for i, (ch, vals) in enumerate(e["rmse"].items()):
            share = f"{e['stable']}/{e['n']}" if i == 0 else ""
            pct = " ".join(f"{vals['p' + str(p)]:>8.4f}" for p in _PCTS)
            lines.append(
                f"{c if i == 0 else '':<10} {share:>9} {'rmse ' + ch.split('_')[0]:<11} {pct} {vals['max']:>8.4f}"
            )
    lines.append("")
    lines.append("RMSE units: u m/s, q and r deg/s. Worst runs (failed first):")
    for c, e in summary["controllers"].items():
        for w in e["worst"]:
            lines.append(
                f"  {c:<8} run {w['run_index']:>4} {w['scenario']:<10} {'stable' if w['stable'] else w['reason']:<16}"
                f" rmse u {w['rmse_u_m_s']:.3f} q {w['rmse_q_deg_s']:.2f} r {w['rmse_r_deg_s']:.2f}"
                f" current {w['current_speed_m_s']:.2f} m/s"
            )
    return "\n".join(lines)


def write_figures(spec: CampaignSpec, cols: dict[str, np.ndarray], summary: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 4))
    for ax, (ch, unit, k) in zip(axes, _CHANNELS, strict=True):
        data = []
        for c in spec.controllers:
            v = cols.get(f"m.channels.{ch}.rmse", np.array([]))[cols["controller"] == c] * k
            data.append(v[np.isfinite(v)])
        ax.boxplot(data, tick_labels=list(spec.controllers))
        ax.set_title(f"RMSE {ch} ({unit})")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"campaign {spec.name}: {spec.runs} draws per controller")
    fig.tight_layout()
    fig.savefig(out / "fig_rmse_box.png", dpi=110)
    plt.close(fig)
    by_key = {(j.scenario_index, j.draw.index, j.controller): j for j in jobs_of(spec)}
    for c, e in summary["controllers"].items():
        if not e["worst"]:
            continue
        w = e["worst"][0]
        sc_idx = next(i for i, s in enumerate(spec.scenarios) if s.name == w["scenario"])
        log = simulate(by_key[(sc_idx, w["run_index"], c)]).log  # re-simulated: runs are reproducible
        fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        for ax, (ch, unit, k), col in zip(axes, _CHANNELS, (U, Q, R), strict=True):
            i = "uqr".index(ch)
            ax.plot(log.t, log.refs[:, i] * k, "k--", label="reference")
            ax.plot(log.t, log.states[:, col] * k, label=c)
            ax.set_ylabel(f"{ch} ({unit})")
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="best")
        axes[-1].set_xlabel("time (s)")
        axes[0].set_title(f"{c}: worst run {w['run_index']} ({w['reason'] or 'stable'})")
        fig.tight_layout()
        fig.savefig(out / f"fig_worst_{c}.png", dpi=110)
        plt.close(fig)
