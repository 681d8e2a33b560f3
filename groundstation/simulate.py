"""`groundstation simulate`: the whole game in one process, with results and plots."""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

from groundstation.mission import Mission, MissionError, load_mission
from groundstation.model.attacks import AttackKind
from groundstation.model.game import UpdateRecord, planner_for, play
from groundstation.model.schedule import WORST, AttackSpec
from groundstation.protocol.flags import check
from groundstation.results import plots
from groundstation.results.document import results_dict, write_results

ATTACK_CHOICES = ("mission", "none", *AttackKind, "all")


class SimulateConfigError(ValueError):
    """A simulate option is invalid; the message names the flag and the reason."""


@dataclass(frozen=True, kw_only=True)
class SimulateConfig:
    """What `simulate` was asked to do, validated once (:class:`SimulateConfigError`)."""

    mission_path: Path
    out_dir: Path | None = None
    attack: str = "mission"
    updates: int | None = None
    attack_start: int = 6
    attack_duration: int = 2  # 0: until the end
    team_optimal: bool = True
    quiet: bool = False

    def __post_init__(self) -> None:
        if self.attack not in ATTACK_CHOICES:
            raise SimulateConfigError(f"--attack must be one of {', '.join(ATTACK_CHOICES)}, "
                                      f"got {self.attack!r}")
        try:
            check("--updates", self.updates, optional=True)
            check("--attack-start", self.attack_start)
            check("--attack-duration", self.attack_duration)
        except ValueError as exc:
            raise SimulateConfigError(str(exc)) from None

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> SimulateConfig:
        """The config of ``groundstation simulate``'s parsed flags."""
        return cls(mission_path=args.mission, out_dir=args.out, attack=args.attack,
                   updates=args.updates, attack_start=args.attack_start,
                   attack_duration=args.attack_duration, team_optimal=not args.no_team_optimal,
                   quiet=args.quiet)


def scenarios(mission: Mission, attack: str, updates: int | None = None, attack_start: int = 6,
              attack_duration: int = 2) -> dict[str, Mission]:
    """The runs to play (``simulate`` and ``drill`` alike): name -> mission with its attacks.

    ``attack``: "mission" (as written), "none", a kind (only the mission's attacks of that
    kind, or a worst-case one from ``attack_start`` for ``attack_duration`` updates, 0: to
    the end) or "all" (no attack, then one run per kind).
    """
    if attack == "mission":
        return {"mission": mission}
    if attack == "none":
        return {"none": mission.with_attacks(())}
    kinds = tuple(AttackKind) if attack == "all" else (AttackKind(attack),)
    runs = {"none": mission.with_attacks(())} if attack == "all" else {}
    last = updates or mission.game.updates
    for kind in kinds:
        own = tuple(a for a in mission.attacks if a.kind == kind)
        if not own:
            if attack_start > last:
                raise MissionError(f"--attack-start {attack_start} is after the last update "
                                   f"({last})")
            own = (AttackSpec(kind, attack_start, attack_duration or None, WORST),)
        runs[kind.value] = mission.with_attacks(own)
    return runs


def default_out(mission: Mission) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{mission.name}-{stamp}"
    out, i = base, 1
    while out.exists():
        i += 1
        out = Path(f"{base}-{i}")
    return out


def _row(rec: UpdateRecord) -> str:
    alpha = "-" if math.isnan(rec.sdp_alpha) else f"{rec.sdp_alpha:.4f}"
    attack = ",".join(a.kind for a in rec.attacks) or "-"
    return (f"{rec.k:>3} {rec.team or '-':>5} {rec.lambda2:>9.4f} {alpha:>9} {rec.status:>10} "
            f"{rec.solve_ms:>8.1f} {attack:>8}")


def run(cfg: SimulateConfig) -> int:
    """Play every requested scenario, write results.json and the plots; 0 on success."""
    console = Console(highlight=False, quiet=cfg.quiet, soft_wrap=True)
    mission = load_mission(cfg.mission_path)
    runs = scenarios(mission, cfg.attack, cfg.updates, cfg.attack_start, cfg.attack_duration)
    out = cfg.out_dir or default_out(mission)
    out.mkdir(parents=True, exist_ok=True)
    planner = planner_for(mission.game_spec())
    docs: dict[str, dict] = {}
    n = cfg.updates or mission.game.updates
    for i, (name, m) in enumerate(runs.items()):
        console.print(f"[bold]{m.name}[/bold] run '{name}': {len(m.vehicle_ids)} robots, "
                      f"{n} updates, attacks: "
                      + (", ".join(f"{a.kind}@{a.start_update}" for a in m.attacks) or "none"))
        console.print("  k  team   lambda2     alpha     status solve_ms   attack")
        progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                            console=console, transient=True, disable=cfg.quiet)
        with progress:
            task = progress.add_task(f"run {name}", total=n)

            def show(rec: UpdateRecord, progress: Progress = progress, task: int = task) -> None:
                progress.console.print(_row(rec))
                progress.advance(task)

            t0 = time.perf_counter()
            result = play(m.game_spec(), planner, cfg.updates, show, cfg.team_optimal)
        doc = results_dict(result, m, {"run": name, "wall_s": time.perf_counter() - t0})
        run_dir = out if i == 0 else out / name
        write_results(run_dir / "results.json", doc)
        plots.configuration_figure(doc, m.links, run_dir / "fig2a_configuration.png")
        plots.lambda2_figure(doc, run_dir / "fig2b_lambda2.png")
        docs[name] = doc
        _summary(console, doc)
    if "none" in docs and len(docs) > 1:
        comparison = compare_to_baseline(docs)
        write_results(out / "comparison.json", comparison)
        for row in comparison["ranking"]:
            console.print(f"  vs no attack: {row['run']:>4} max loss {row['max_loss']:.4f} "
                          f"at update {row['max_loss_update']}, final loss {row['final_loss']:.4f}")
    if any(d["attack_analysis"] for d in docs.values()):
        title = f"{mission.name}: lambda_2 under worst-case attacks (Fig. 3)"
        plots.attacks_figure(docs, out / "fig3_attacks.png", title)
    console.print(f"results and plots in {out}/")
    return 0


def compare_to_baseline(docs: dict[str, dict]) -> dict:
    """Each attacked run's lambda_2 loss against the attack-free run, worst first."""
    base = [u["lambda2"] for u in docs["none"]["updates"]]
    rows = []
    for name, doc in docs.items():
        if name == "none":
            continue
        loss = [b - u["lambda2"] for b, u in zip(base, doc["updates"], strict=True)]
        worst = max(range(len(loss)), key=lambda i: loss[i])
        rows.append({"run": name, "max_loss": loss[worst], "max_loss_update": worst + 1,
                     "final_loss": loss[-1], "loss_per_update": loss})
    rows.sort(key=lambda r: -r["max_loss"])
    return {"baseline": "none", "ranking": rows}


def _summary(console: Console, doc: dict) -> None:
    conv = doc["converged_at"]
    opt = doc["team_optimal_lambda2"]
    line = (f"  initial lambda2 {doc['initial_lambda2']:.4f} -> final {doc['final_lambda2']:.4f}; "
            f"equilibrium at update {conv if conv is not None else 'not reached'}")
    if opt:
        line += f"; team optimum {opt:.4f} ({100 * doc['final_lambda2'] / opt:.1f}%)"
    console.print(line)
    for a in doc["attack_analysis"]:
        r = a["resilience"]
        rec = r["updates_to_recover"]
        back = f"back to 95% after {rec} updates" if rec is not None else "never back to 95%"
        console.print(f"  {a['kind']} on {a['target']} from update {a['start_update']}: "
                      f"drop {r['drop_at_onset']:.4f}, worst {r['worst']:.4f}, {back}, "
                      f"final {100 * r['recovered_fraction']:.1f}% of pre-attack")
