"""The house's rules, read from the code: imports run one way, no module imports itself back
through others, and every key is spelled once.

Every package (and each flat module of ``groundstation``) is a unit of :data:`LAYERS`, which
names the units it may import (``docs/architecture.md`` draws them): ``model`` and
``protocol`` at the bottom, importing nothing of the project; ``mission``, ``transport``,
``security``, ``attack_kinds``, ``believed``, ``recording`` and ``results`` on them; the processes and tools
(``foxglove``, ``analyze``, ``simulate``, ``study``, ``planner``, ``drill``, ``sim_vehicles``)
above; the two command lines on top.
"""

from __future__ import annotations

import ast
import io
import subprocess
import sys
import tokenize
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ("groundstation", "sim_vehicles", "benchmarks", "docs")
PROJECT = ("groundstation", "sim_vehicles")

G = "groundstation."
_BASE = (G + "model", G + "protocol")
#: unit -> the units it may import (besides itself)
LAYERS: dict[str, tuple[str, ...]] = {
    "groundstation": (),
    G + "model": (),
    G + "protocol": (),
    G + "mission": _BASE,
    G + "transport": (G + "protocol",),
    G + "security": (G + "protocol",),
    G + "attack_kinds": _BASE,
    G + "believed": (*_BASE, G + "attack_kinds"),
    G + "recording": (G + "protocol", G + "transport"),
    G + "results": (*_BASE, G + "mission", G + "attack_kinds"),
    G + "foxglove": (*_BASE, G + "mission", G + "transport", G + "attack_kinds", G + "believed",
                     G + "recording"),
    G + "analyze": (*_BASE, G + "mission", G + "transport", G + "recording"),
    G + "simulate": (*_BASE, G + "mission", G + "results"),
    G + "study": (*_BASE, G + "mission", G + "attack_kinds", G + "results", G + "simulate",
                  G + "analyze"),
    G + "planner": (*_BASE, G + "mission", G + "transport", G + "security", G + "attack_kinds",
                    G + "believed", G + "recording", G + "foxglove"),
    G + "drill": (*_BASE, G + "mission", G + "transport", G + "security", G + "attack_kinds",
                  G + "believed", G + "recording", G + "results", G + "foxglove", G + "simulate",
                  G + "planner"),
    G + "cli": tuple(G + u for u in (
        "model", "protocol", "mission", "transport", "security", "attack_kinds", "believed",
        "recording",
        "results", "foxglove", "analyze", "simulate", "study", "planner", "drill")),
    "sim_vehicles": (*_BASE, G + "mission", G + "transport", G + "security", G + "attack_kinds"),
    "sim_vehicles.cli": (*_BASE, G + "mission", G + "transport", G + "security",
                         G + "attack_kinds", "sim_vehicles"),
}


def _module(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _modules(root: Path = ROOT, packages: tuple[str, ...] = PROJECT) -> dict[str, Path]:
    return {_module(p, root): p for pkg in packages for p in sorted((root / pkg).rglob("*.py"))}


def _imported(path: Path, known: dict[str, Path] | None = None) -> set[str]:
    """Project modules ``path`` imports: absolute imports anywhere in the file (inside
    functions and ``if TYPE_CHECKING:`` too); ``from a import b`` names ``a.b`` when that is
    a module of ``known``, else ``a``."""
    known = known if known is not None else {}
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out |= {f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in known
                    else node.module for a in node.names}
    return {m for m in out if m.split(".")[0] in PROJECT}


def _imports(path: Path) -> set[str]:
    """Project names imported by ``path``: each module, and ``module.name`` for a from-import."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in out if m.split(".")[0] in PROJECT}


def _files(*packages: str) -> list[Path]:
    return sorted(p for pkg in packages for p in (ROOT / pkg).rglob("*.py"))


def _within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def _unit(module: str) -> str | None:
    """The longest unit of :data:`LAYERS` that holds ``module`` (``groundstation`` holds only
    its ``__init__``: a new flat module needs its own row)."""
    return max((u for u in LAYERS if module == u or (u != "groundstation" and _within(module, u))),
               key=len, default=None)


def import_graph(root: Path = ROOT, packages: tuple[str, ...] = PROJECT) -> nx.DiGraph:
    """Module -> module import edges of ``packages`` under ``root``."""
    mods = _modules(root, packages)
    g = nx.DiGraph()
    g.add_nodes_from(mods)
    for mod, path in mods.items():
        for imp in _imported(path, mods):
            target = imp if imp in mods else ".".join(imp.split(".")[:-1])
            if target in mods and target != mod:
                g.add_edge(mod, target)
    return g


def cycles(g: nx.DiGraph) -> list[list[str]]:
    return [sorted(c) for c in nx.strongly_connected_components(g) if len(c) > 1]


def test_every_module_belongs_to_a_layer():
    assert [m for m in _modules() if _unit(m) is None] == []


def test_each_layer_imports_only_what_it_may():
    offenders = []
    for mod, path in _modules().items():
        unit = _unit(mod)
        for imp in _imported(path, _modules()):
            other = _unit(imp)
            if other != unit and other not in LAYERS[unit]:
                offenders.append(f"{mod} ({unit}) imports {imp} ({other})")
    assert offenders == []


def test_no_import_cycle_lazy_imports_included():
    assert cycles(import_graph()) == []


def test_the_cycle_finder_finds_a_lazy_cycle(tmp_path):
    pkg = tmp_path / "groundstation"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from groundstation.b import f\n")
    (pkg / "b.py").write_text("def f():\n    from groundstation import a\n")
    (pkg / "c.py").write_text("import groundstation.a\n")
    assert cycles(import_graph(tmp_path, ("groundstation",))) == [["groundstation.a",
                                                                   "groundstation.b"]]


def test_nothing_but_the_command_lines_imports_a_cli():
    offenders = [f"{_module(p)} imports {imp}" for p in _files("groundstation", "sim_vehicles")
                 for imp in _imports(p)
                 if imp.endswith(".cli") and not _module(p).endswith(".cli")]
    assert offenders == []


def test_groundstation_never_imports_sim_vehicles():
    offenders = [f"{_module(p)} imports {imp}" for p in _files("groundstation")
                 for imp in _imports(p) if _within(imp, "sim_vehicles")]
    assert offenders == []


def test_importing_the_model_loads_no_mission_protocol_or_transport():
    code = ("import sys, groundstation.model.game, groundstation.model.planning\n"
            "print(sorted(m for m in sys.modules if m.startswith(('groundstation.mission', "
            "'groundstation.transport', 'groundstation.protocol'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         timeout=120).stdout.strip()
    assert out == "[]"


def test_importing_the_protocol_loads_no_model_or_transport():
    code = ("import sys, groundstation.protocol.picture, groundstation.protocol.sim, "
            "groundstation.protocol.swarm, groundstation.protocol.keys, "
            "groundstation.protocol.mavlink_codec, groundstation.protocol.tlog\n"
            "print(sorted(m for m in sys.modules if m.startswith(('groundstation.model', "
            "'groundstation.mission', 'groundstation.transport', 'zenoh'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         timeout=120).stdout.strip()
    assert out == "[]"


SPACES = ("swarm/", "sim/", "picture/", "drill/")


def _key_literals(path: Path, root: Path = ROOT) -> list[str]:
    """String literals (f-strings included) that start with a key space, with their line."""
    found = []
    for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
        if tok.type != tokenize.STRING:
            continue
        body = tok.string.lstrip("rbfuRBFU")
        body = body[3:] if body[:3] in ('"""', "'''") else body[1:]
        if body.startswith(SPACES):
            found.append(f"{path.relative_to(root)}:{tok.start[0]}: {tok.string[:50]}")
    return found


def test_every_key_expression_is_spelled_once_in_protocol_keys():
    keys_py = ROOT / "groundstation" / "protocol" / "keys.py"
    assert _key_literals(keys_py) == []  # keys.py composes them from SWARM, SIM, PICTURE, DRILL
    offenders = [hit for p in _files(*SOURCES) if p != keys_py for hit in _key_literals(p)]
    assert offenders == []


def test_the_key_literal_finder_finds_what_it_looks_for(tmp_path):
    sample = tmp_path / "probe.py"
    sample.write_text('a = "swarm/x"\nb = f"sim/{a}"\nc = """picture/**"""\nd = "pictures"\n'
                      'e = "the swarm/ key"\n')
    assert [h.split(":")[1] for h in _key_literals(sample, tmp_path)] == ["1", "2", "3"]
