"""A study's figures: which attack hurts most (shares with 95% intervals), the losses'
distributions, and lambda_2 over the updates per attack (mean and spread)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.results.plots import RUN_COLOURS  # noqa: E402

MODES = ("transient", "persistent")


def _colour(kind: str) -> str:
    return {str(k): c for k, c in RUN_COLOURS.items()}.get(kind, "grey")


def ranking_figure(summary: dict, path: Path) -> Path:
    """Bar chart: the share of missions in which each attack caused the deepest loss and the
    deepest immediate drop, per mode, with Wilson 95% intervals."""
    modes = [m for m in MODES if m in summary["ranking"]]
    fig, axes = plt.subplots(1, max(len(modes), 1), figsize=(5.5 * max(len(modes), 1), 4),
                             squeeze=False)
    for ax, mode in zip(axes[0], modes, strict=False):
        r = summary["ranking"][mode]
        kinds = list(r["max_loss"])
        x = np.arange(len(kinds))
        for off, key, hatch in ((-0.2, "max_loss", ""), (0.2, "loss_at_onset", "//")):
            s = [r[key][k] for k in kinds]
            share = np.array([v["share"] or 0.0 for v in s])
            err = np.clip(np.array([[share[i] - (v["low"] or 0.0), (v["high"] or 0.0) - share[i]]
                                    for i, v in enumerate(s)]).T, 0.0, None)
            ax.bar(x + off, share, 0.38, yerr=err, capsize=4, hatch=hatch,
                   color=[_colour(k) for k in kinds], edgecolor="black",
                   label="deepest loss" if key == "max_loss" else "deepest loss at the onset")
        ax.set_xticks(x, kinds)
        ax.set_ylim(0, 1)
        n = r["max_loss"][kinds[0]]["n"] if kinds else 0
        ax.set_title(f"{mode} attacks: hurts most ({n} missions)")
        ax.set_ylabel("share of missions (95% interval)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def losses_figure(rows: Sequence[dict], path: Path) -> Path:
    """Box plots of each attack's deepest loss against the attack-free game, per mode."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, mode in zip(axes, MODES, strict=True):
        kinds = sorted({r["attack"] for r in rows if r["mode"] == mode})
        data = [[r["max_loss"] for r in rows if r["mode"] == mode and r["attack"] == k]
                for k in kinds]
        if data:
            box = ax.boxplot(data, patch_artist=True)
            ax.set_xticks(range(1, len(kinds) + 1), kinds)
            for patch, k in zip(box["boxes"], kinds, strict=True):
                patch.set_facecolor(_colour(k))
        ax.set_title(f"{mode}: loss of lambda_2 against no attack")
        ax.set_xlabel("attack")
    axes[0].set_ylabel("deepest loss of lambda_2")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def lambda2_figure(rows: Sequence[dict], path: Path) -> Path:
    """lambda_2 after each update: the mean over missions (line) and the 10-90% band, for the
    attack-free game and each attack, one panel per mode."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, mode in zip(axes, MODES, strict=True):
        for kind in ["none", *sorted({r["attack"] for r in rows if r["mode"] == mode})]:
            series = [r["lambda2"] for r in rows
                      if r["attack"] == kind and (kind == "none" or r["mode"] == mode)]
            if not series:
                continue
            a = np.array(series, dtype=float)
            k = np.arange(1, a.shape[1] + 1)
            ax.plot(k, a.mean(axis=0), color=_colour(kind), label=kind)
            ax.fill_between(k, np.percentile(a, 10, axis=0), np.percentile(a, 90, axis=0),
                            color=_colour(kind), alpha=0.15)
        ax.set_title(f"{mode} attacks")
        ax.set_xlabel("update")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("lambda_2 (mean, 10-90% band)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
