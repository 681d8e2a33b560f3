"""The paper's figures from results documents: Fig. 2a, Fig. 2b and Fig. 3."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.attack_kinds import PLAYS, effects  # noqa: E402
from groundstation.model.links import LinkModel, weight_matrix  # noqa: E402

TEAM_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
RUN_COLOURS = {"none": "black", **{kind: p.colour for kind, p in PLAYS.items()}}


def _series(doc: dict) -> tuple[np.ndarray, np.ndarray]:
    k = np.array([0] + [u["k"] for u in doc["updates"]])
    lam = np.array([doc["initial_lambda2"]] + [u["lambda2"] for u in doc["updates"]], dtype=float)
    return k, lam


def configuration_figure(doc: dict, links: LinkModel, path: Path) -> Path:
    """Fig. 2a: 3-D trajectories of both layers and the links at the end."""
    names = sorted(set(doc["teams"]), key=doc["teams"].index)
    team_index = np.array([names.index(t) for t in doc["teams"]])
    traj = np.array([doc["initial_positions"]] + [u["positions"] for u in doc["updates"]])
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    final = traj[-1]
    w = weight_matrix(final, team_index, links)
    removed = set()
    if doc["updates"]:  # robots the attacks in force at the end take off the network
        ids = doc["vehicles"]
        in_force = [(a["kind"], [ids.index(v) for v in (a["target"] if isinstance(a["target"], list)
                                                        else [a["target"]])])
                    for a in doc["updates"][-1].get("attacks", [])]
        removed = set(effects(in_force).removed)
    n = len(final)
    for i in range(n):
        for j in range(i + 1, n):
            if w[i, j] > 0 and i not in removed and j not in removed:
                seg = final[[i, j]]
                ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="grey",
                        alpha=0.15 + 0.6 * float(w[i, j]), lw=0.8)
    for t, name in enumerate(names):
        idx = np.flatnonzero(team_index == t)
        c = TEAM_COLOURS[t % len(TEAM_COLOURS)]
        for i in idx:
            ax.plot(traj[:, i, 0], traj[:, i, 1], traj[:, i, 2], color=c, lw=1.0, alpha=0.7)
        ax.scatter(*traj[0, idx].T, facecolors="none", edgecolors=c, s=30, label=f"{name} start")
        ax.scatter(*final[idx].T, color=c, s=40, label=f"{name} end")
    for i in removed:
        ax.scatter(*final[i], marker="x", color="red", s=80, label="removed (DoS)")
    ax.set_xlabel("east x (m)")
    ax.set_ylabel("north y (m)")
    ax.set_zlabel("up z (m)")
    ax.set_title(f"{doc.get('mission', '')}: configuration trajectory (Fig. 2a)")
    ax.legend(loc="upper left", fontsize=7)
    return _save(fig, path)


def lambda2_figure(doc: dict, path: Path) -> Path:
    """Fig. 2b: lambda_2 per update, the equilibrium and the team optimum."""
    k, lam = _series(doc)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(k, lam, marker="o", ms=3, color="black", label="lambda_2 (game)")
    if doc.get("team_optimal_lambda2"):
        ax.axhline(doc["team_optimal_lambda2"], ls="--", color="tab:red", label="team optimum")
    if doc.get("converged_at") is not None:
        ax.axvline(doc["converged_at"], ls=":", color="tab:green",
                   label=f"equilibrium (k = {doc['converged_at']})")
    return _save_lambda2(fig, ax, "lambda_2 per update (Fig. 2b)", path)


def attacks_figure(runs: dict[str, dict], path: Path, title: str) -> Path:
    """Fig. 3: lambda_2 under each attack against no attack, attack windows shaded; a drill's
    run also dashes simulate's game of the same attack (``attacks[].predicted.lambda2``)."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name, doc in runs.items():
        k, lam = _series(doc)
        label = name if name == "none" else f"{name} ({_target_label(doc)})"
        line, = ax.plot(k, lam, marker="o", ms=3, color=RUN_COLOURS.get(name, None), label=label)
        for a in doc.get("attacks") or []:  # a drill's: simulate's game of the same attack
            series = (a.get("predicted") or {}).get("lambda2")
            if series:
                ax.plot(range(len(series)), series, ls="--", lw=1, color=line.get_color(),
                        label=f"{name}: simulate's prediction")
        for a in doc.get("attack_analysis", []):
            end = a["start_update"] + (a["duration_updates"] or (len(doc["updates"]) + 1 - a["start_update"]))
            ax.axvspan(a["start_update"] - 0.5, end - 0.5, color="grey", alpha=0.06)
    ax.set_xlabel("update k")
    ax.set_ylabel("algebraic connectivity lambda_2")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _target_label(doc: dict) -> str:
    targets = [a["target"] for a in doc.get("attack_analysis", [])]
    return ", ".join("-".join(t) if isinstance(t, list) else t for t in targets)


def _save_lambda2(fig: plt.Figure, ax: plt.Axes, title: str, path: Path) -> Path:
    """Label a lambda_2-per-update plot and save it."""
    ax.set_xlabel("update k")
    ax.set_ylabel("algebraic connectivity lambda_2")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def truth_belief_figure(doc: dict, path: Path) -> Path:
    """TRUE lambda_2 (simulator truth) against the BELIEVED one (the planners' picture)."""
    k = np.array([u["k"] for u in doc["updates"]])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(k, doc["lambda2_truth"], marker="o", ms=3, color="black", label="TRUE (sim/**)")
    believed = [np.nan if b is None else b for b in doc["lambda2_believed"]]
    ax.plot(k, believed, marker="x", ms=4, ls="--", color="tab:orange", label="BELIEVED (picture/**)")
    return _save_lambda2(fig, ax, "drill: truth against belief", path)
