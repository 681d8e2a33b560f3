"""The figures of ``groundstation analyze``: lambda_2 over time with the events, the tracks of
both layers with their links at chosen times, and the measured link qualities over time."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.analyze.logdata import Event, Grid  # noqa: E402
from groundstation.model.links import LinkModel, weight_matrix  # noqa: E402

TEAM_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown")
#: Event kinds drawn on the lambda_2 timeline, and their colours (others are listed only).
MARKED = {"vehicle_lost": "tab:red", "vehicle_back": "tab:green", "link_lost": "tab:purple",
          "link_back": "tab:cyan", "node_isolated": "darkred", "node_back": "darkgreen",
          "spoof_suspected": "tab:orange", "spoof_cleared": "gold", "alert": "black",
          "failsafe": "tab:pink", "damage": "grey"}


def lambda2_figure(grid: Grid, lam_pos: np.ndarray | None, lam_meas: np.ndarray,
                   events: Sequence[Event], path: Path, time_label: str,
                   lam_truth: np.ndarray | None = None) -> Path | None:
    """lambda_2 from positions (None without a link law), measured and TRUE where known,
    with events as lines; None (nothing written) when no series has a value."""
    series = [(lam_pos, dict(color="tab:blue", label="lambda_2 from positions (believed)")),
              (lam_meas, dict(color="tab:orange", label="lambda_2 from measured links")),
              (lam_truth, dict(color="black", ls="--", label="lambda_2 TRUE"))]
    series = [(y, style) for y, style in series if y is not None and np.isfinite(y).any()]
    if not series:
        return None
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for y, style in series:
        ax.plot(grid.t_s, y, zorder=3, **style)  # above the event lines
    at: dict[str, list[float]] = {}
    for e in events:
        if e.kind in MARKED:
            at.setdefault(e.kind, []).append(e.t_s)
    for kind, times in at.items():  # one collection a kind: an hour may hold 20,000 events
        ax.vlines(times, 0.0, 1.0, transform=ax.get_xaxis_transform(), colors=MARKED[kind],
                  lw=0.8, alpha=0.7, zorder=1, label=kind.replace("_", " "))
    ax.set_xlabel(time_label)
    ax.set_ylabel("lambda_2")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def snapshot_times(grid: Grid, count: int = 3) -> list[int]:
    """Grid indices of ``count`` snapshots: the first and last step with 2+ vehicles present
    and evenly between."""
    busy = np.flatnonzero(grid.present.sum(axis=0) >= 2)
    if busy.size == 0:
        return []
    return sorted({int(i) for i in np.linspace(busy[0], busy[-1], count).round()})


def map_figure(grid: Grid, links: LinkModel | None, team_names: Sequence[str], path: Path,
               steps: Sequence[int] | None = None) -> Path:
    """Tracks of every vehicle seen from above (colour per team) and, beside, the links at
    ``steps`` (default :func:`snapshot_times`) shaded by their model weight (the tracks
    alone without a link law)."""
    steps = [] if links is None else list(snapshot_times(grid) if steps is None else steps)
    fig, axes = plt.subplots(1, 1 + len(steps), figsize=(4.2 * (1 + len(steps)), 4.2),
                             squeeze=False)
    ax0 = axes[0, 0]
    for i, v in enumerate(grid.vehicle_ids):
        p = grid.positions_enu_m[i]
        c = TEAM_COLOURS[int(grid.team_index[i]) % len(TEAM_COLOURS)]
        ax0.plot(p[:, 0], p[:, 1], color=c, lw=1)
        ok = np.flatnonzero(grid.present[i])
        if ok.size:
            ax0.plot(*p[ok[-1], :2], "o", color=c, ms=4)
            ax0.annotate(v, p[ok[-1], :2], fontsize=6)
    ax0.set_title("tracks (east, north m)", fontsize=9)
    for t, name in enumerate(team_names):
        ax0.plot([], [], color=TEAM_COLOURS[t % len(TEAM_COLOURS)], label=name)
    ax0.legend(fontsize=7)
    for ax, k in zip(axes[0, 1:], steps, strict=True):
        here = grid.present[:, k]
        x = np.nan_to_num(grid.positions_enu_m[:, k])
        w = weight_matrix(x, grid.team_index, links)
        idx = np.flatnonzero(here)
        for a in idx:
            for b in idx[idx > a]:
                if w[a, b] > 0:
                    ax.plot(x[[a, b], 0], x[[a, b], 1], color="grey", alpha=float(w[a, b]), lw=1)
        for i in idx:
            ax.plot(*x[i, :2], "o", ms=4,
                    color=TEAM_COLOURS[int(grid.team_index[i]) % len(TEAM_COLOURS)])
        ax.set_title(f"links at t = {grid.t_s[k]:.1f} s", fontsize=9)
    for ax in axes[0]:
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def quality_figure(grid: Grid, path: Path, max_pairs: int = 60) -> Path | None:
    """Heat map of the measured quality of each pair (mean of both ends' tables) over time;
    None when no table was logged."""
    q = grid.quality
    if not np.isfinite(q).any():
        return None
    n = len(grid.vehicle_ids)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    with warnings.catch_warnings():  # a pair neither end has a table for stays NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        m = np.array([np.nanmean(np.stack([q[:, a, b], q[:, b, a]]), axis=0) for a, b in pairs])
    keep = np.argsort(-np.nan_to_num(m).max(axis=1))[:max_pairs]
    keep = np.sort(keep)
    fig, ax = plt.subplots(figsize=(9, max(2.5, 0.16 * len(keep) + 1)))
    im = ax.imshow(m[keep], aspect="auto", interpolation="nearest", vmin=0, vmax=1,
                   cmap="viridis", extent=(grid.t_s[0], grid.t_s[-1], len(keep) - 0.5, -0.5))
    ax.set_yticks(range(len(keep)))
    ax.set_yticklabels([f"{grid.vehicle_ids[pairs[i][0]]}-{grid.vehicle_ids[pairs[i][1]]}"
                        for i in keep], fontsize=5)
    ax.set_xlabel("t (s)")
    fig.colorbar(im, ax=ax, label="measured link quality")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
