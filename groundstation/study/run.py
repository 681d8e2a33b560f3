"""`groundstation study`: generate missions, play them on a process pool or Ray, keep every
finished mission as it arrives, and write the findings.

An output folder holds ``study_config.json`` (what was asked), ``missions.jsonl`` (one line
per finished mission: its TOML and its rows, appended as each finishes, so an interrupted
study loses nothing finished and ``--resume DIR`` plays only the rest), and, once the
missions are in (or at an interruption, for those finished), ``study.json`` (the findings),
``study.parquet`` (one row per mission and run), ``missions/*.toml`` and the figures.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from groundstation.attack_kinds import KINDS
from groundstation.model.links import LinkModel, LinkParams
from groundstation.protocol.flags import check
from groundstation.study.generate import GenerateError, MissionShape, generate, parse_size

if TYPE_CHECKING:
    from groundstation.study.tasks import StudyTask

log = logging.getLogger(__name__)

CONFIG = "study_config.json"
ROWS = "missions.jsonl"
KIND_CHOICES = KINDS


class StudyError(ValueError):
    """Bad study input (one line: the flag or file and the reason)."""


@dataclass(frozen=True, kw_only=True)
class StudyConfig:
    """What a study plays: ``missions`` of ``shape`` from ``seed``, attack ``kinds``."""

    shape: MissionShape = field(default_factory=MissionShape)
    missions: int = 200
    seed: int = 0
    kinds: tuple[str, ...] = KIND_CHOICES
    team_optimal: bool = True

    def __post_init__(self) -> None:
        try:
            check("--missions", self.missions)
            check("--seed", self.seed)
        except ValueError as exc:
            raise StudyError(str(exc)) from None
        bad = [k for k in self.kinds if k not in KIND_CHOICES]
        if bad:
            raise StudyError(f"--attacks: unknown {', '.join(bad)} (choose from gps,jam,dos "
                             "or none)")

    def tasks(self, skip: set[int] = frozenset()) -> list[StudyTask]:
        from groundstation.study.tasks import StudyTask

        return [StudyTask(self.shape, self.seed, i, self.kinds, self.team_optimal)
                for i in range(self.missions) if i not in skip]

    def to_json(self) -> dict:
        d = asdict(self)
        d["shape"]["links"] = {k: asdict(v) for k, v in
                               (("same_team", self.shape.links.same_team),
                                ("cross_team", self.shape.links.cross_team))}
        return d

    @classmethod
    def from_json(cls, d: dict, source: str) -> StudyConfig:
        try:
            s = dict(d["shape"])
            s["links"] = LinkModel(LinkParams(**s["links"]["same_team"]),
                                   LinkParams(**s["links"]["cross_team"]))
            s["altitude_m"] = tuple(s["altitude_m"])
            return cls(shape=MissionShape(**s), missions=int(d["missions"]), seed=int(d["seed"]),
                       kinds=tuple(d["kinds"]), team_optimal=bool(d["team_optimal"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise StudyError(f"{source}: not a study configuration ({exc})") from None


def parse_kinds(text: str) -> tuple[str, ...]:
    if text.strip() == "none":
        return ()
    return tuple(k.strip() for k in text.split(",") if k.strip())


def config_from_args(args: argparse.Namespace) -> StudyConfig:
    """The study asked for by the flags (for ``--resume``: the folder's own)."""
    from groundstation.analyze.sources import AnalyzeError, parse_links

    if args.resume is not None:
        path = Path(args.resume) / CONFIG
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            raise StudyError(f"--resume {args.resume}: no {CONFIG} (not a study folder)") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise StudyError(f"{path}: cannot read: {exc}") from None
        return StudyConfig.from_json(doc, str(path))
    uavs, ugvs = parse_size(args.size)
    try:
        links = parse_links(args.links) if args.links else MissionShape().links
    except AnalyzeError as exc:
        raise StudyError(str(exc)) from None
    shape = MissionShape(uavs=uavs, ugvs=ugvs, layout=args.layout, links=links,
                         updates=args.updates, method=args.method)
    return StudyConfig(shape=shape, missions=args.missions, seed=args.seed,
                       kinds=parse_kinds(args.attacks), team_optimal=not args.no_team_optimal)


def read_finished(path: Path) -> tuple[list[dict], int]:
    """Finished missions of ``missions.jsonl`` and how many damaged lines were skipped (a
    study killed mid-write leaves its last line cut)."""
    done, damaged = {}, 0
    if not path.exists():
        return [], 0
    for line in path.read_text().splitlines():
        try:
            m = json.loads(line)
            done[int(m["index"])] = m
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            damaged += 1
    return [done[i] for i in sorted(done)], damaged


def open_sink(path: Path):
    """``missions.jsonl`` opened to append, a line cut by a kill first closed with a newline
    (so that the next mission's line is not glued to it)."""
    cut = path.exists() and path.stat().st_size > 0 and not path.read_bytes().endswith(b"\n")
    sink = open(path, "a")  # noqa: SIM115 - the caller's with-block closes it
    if cut:
        sink.write("\n")
    return sink


def throughput(finished: list[dict], played: int, wall_s: float, workers: int | None) -> dict:
    """How fast this run played: ``played`` missions in ``wall_s`` on ``workers`` processes
    (None: a Ray cluster's, not counted here), and the missions' mean CPU seconds."""
    cpu = [m["cpu_s"] for m in finished if m.get("cpu_s") is not None]
    rate = played / wall_s if played and wall_s > 0 else None
    return {"missions_played": played, "wall_s": wall_s, "workers": workers,
            "missions_per_s": rate,
            "missions_per_s_per_core": rate / workers if rate and workers else None,
            "cpu_s_per_mission": sum(cpu) / len(cpu) if cpu else None,
            "missions_timed": len(cpu)}


def write_outputs(out: Path, cfg: StudyConfig, finished: list[dict], complete: bool,
                  wall_s: float, backend: str, speed: dict | None = None) -> dict:
    """study.json, study.parquet, missions/*.toml and the figures of the finished missions;
    ``speed`` is this run's :func:`throughput`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from groundstation.study import plots as study_plots
    from groundstation.study.stats import summarise

    rows = [r for m in finished for r in m["rows"]]
    (out / "missions").mkdir(exist_ok=True)
    for m in finished:
        (out / "missions" / f"{m['name']}.toml").write_text(m["toml"])
    summary = summarise(rows, cfg.kinds)
    doc = {"config": cfg.to_json(), "complete": complete, "missions_finished": len(finished),
           "backend": backend, "wall_s": wall_s, "throughput": speed, **summary,
           "files": {"table": "study.parquet", "figures": []}}
    if rows:
        columns = list(dict.fromkeys(k for r in rows for k in r))  # runs differ in columns
        pq.write_table(pa.Table.from_pylist([{k: r.get(k) for k in columns} for r in rows]),
                       out / "study.parquet")
        figs = [study_plots.losses_figure(rows, out / "losses.png"),
                study_plots.lambda2_figure(rows, out / "lambda2.png")]
        if summary["ranking"]:
            figs.append(study_plots.ranking_figure(summary, out / "ranking.png"))
        doc["files"]["figures"] = [p.name for p in figs]
    (out / "study.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")
    return doc


def _headline(console, doc: dict) -> None:
    eq = doc["equilibrium"]
    poa = doc["price_of_anarchy"]
    conv = eq["converged"]
    line = f"  {doc['missions']} missions: equilibrium reached in {conv['hits']}"
    if eq["updates_to_equilibrium"]["mean"] is not None:
        u = eq["updates_to_equilibrium"]
        line += f", after {u['mean']:.1f} updates [{u['low']:.1f}, {u['high']:.1f}]"
    if poa["mean"] is not None:
        line += f"; equilibrium / team optimum {poa['mean']:.3f} [{poa['low']:.3f}, {poa['high']:.3f}]"
    console.print(line)
    for mode, r in doc["ranking"].items():
        shares = ", ".join(f"{k} {v['share']:.0%} [{v['low']:.0%}, {v['high']:.0%}]"
                           for k, v in r["max_loss"].items())
        console.print(f"  {mode}: hurts most (deepest loss): {shares}")
    for c in doc["claims"]:
        console.print(f"  paper: {c['claim']}: {c['verdict']} ({c['why']})")


def run(cfg: StudyConfig, out: Path, *, workers: int | None = None, ray: str | None = None,
        quiet: bool = False) -> int:
    """Play the study into ``out``; 0 when every mission is in, 130 when interrupted."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from groundstation.study.backends import StudyTaskError, run_tasks
    from groundstation.study.tasks import play_mission

    console = Console(highlight=False, quiet=quiet, soft_wrap=True)
    try:
        generate(cfg.shape, cfg.seed, 0)  # a shape that cannot be drawn is bad input, now
    except GenerateError as exc:
        raise StudyError(str(exc)) from None
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / CONFIG
    if cfg_path.exists():
        old = StudyConfig.from_json(json.loads(cfg_path.read_text()), str(cfg_path))
        if old != cfg:
            raise StudyError(f"{out}: holds another study (use --resume {out}, or a new --out)")
    else:
        cfg_path.write_text(json.dumps(cfg.to_json(), indent=2) + "\n")
    finished, damaged = read_finished(out / ROWS)
    if damaged:
        log.warning("%d damaged line(s) of %s skipped: those missions play again", damaged, ROWS)
    tasks = cfg.tasks({m["index"] for m in finished})
    before = len(finished)
    backend = f"ray {ray}" if ray else f"{workers or os.cpu_count()} local processes"
    console.print(f"study of {cfg.missions} missions ({cfg.shape.uavs}+{cfg.shape.ugvs}, "
                  f"{cfg.shape.layout}, seed {cfg.seed}, attacks: "
                  f"{','.join(cfg.kinds) or 'none'}): {len(finished)} finished, "
                  f"{len(tasks)} to play on {backend}")
    t0 = time.perf_counter()
    interrupted = False
    failure: StudyTaskError | None = None
    progress = Progress(TextColumn("missions"), BarColumn(), MofNCompleteColumn(),
                        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                        console=console, disable=quiet)
    try:
        with progress, open_sink(out / ROWS) as sink:
            bar = progress.add_task("missions", total=cfg.missions, completed=len(finished))
            for _, result in run_tasks(play_mission, tasks, workers=workers, ray_address=ray,
                                       on_start=lambda s: progress.console.print(
                                           f"  running on a {s}")):
                sink.write(json.dumps(result) + "\n")
                sink.flush()
                finished.append(result)
                progress.advance(bar)
    except KeyboardInterrupt:
        interrupted = True
    except StudyTaskError as exc:  # the finished missions are kept and written all the same
        failure = exc
    finished.sort(key=lambda m: m["index"])
    wall = time.perf_counter() - t0
    complete = len(finished) == cfg.missions
    played = len(finished) - before
    speed = throughput(finished, played, wall, None if ray else (workers or os.cpu_count()))
    doc = write_outputs(out, cfg, finished, complete, wall, backend, speed)
    if finished:
        _headline(console, doc)
    if played > 0:
        per_core = speed["missions_per_s_per_core"]
        console.print(f"  {played} missions in {wall:.0f} s: {played / wall:.3f} missions/s"
                      + (f", {per_core:.3f} per core" if per_core else "")
                      + (f"; {speed['cpu_s_per_mission']:.1f} CPU s per mission"
                         if speed["cpu_s_per_mission"] else ""))
    if failure is not None:
        raise failure
    if interrupted:
        console.print(f"interrupted: {len(finished)} of {cfg.missions} missions kept in {out}/; "
                      f"continue with: groundstation study --resume {out}")
        return 130
    console.print(f"study in {out}/ (study.json, study.parquet, figures)")
    return 0


