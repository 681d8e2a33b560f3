"""The house's rules, read from the code: imports run one way and every key is spelled once.

Layers, lowest first (``docs/architecture.md``):

- ``groundstation.model`` and ``groundstation.protocol``: pure, import neither each other
  nor anything else of the project;
- ``groundstation.mission`` (builds model specs) and ``groundstation.transport`` (sockets
  and sessions, on the protocol);
- the processes (planner, drill, simulate, analysis, recording, ...) and ``sim_vehicles``;
- ``groundstation.cli`` and ``sim_vehicles.cli`` on top.
"""

from __future__ import annotations

import ast
import io
import subprocess
import sys
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ("groundstation", "sim_vehicles", "benchmarks")


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Project modules imported by ``path`` (absolute imports, also inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in out if m.split(".")[0] in ("groundstation", "sim_vehicles")}


def _files(*packages: str) -> list[Path]:
    return sorted(p for pkg in packages for p in (ROOT / pkg).rglob("*.py"))


def _within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


ALLOWED = {
    "groundstation.model": ("groundstation.model",),
    "groundstation.protocol": ("groundstation.protocol",),
    "groundstation.mission": ("groundstation.model", "groundstation.protocol"),
    "groundstation.transport": ("groundstation.protocol", "groundstation.transport"),
}


def test_lower_layers_import_only_what_is_below_them():
    offenders = []
    for path in _files("groundstation"):
        mod = _module(path)
        rule = next((allowed for layer, allowed in ALLOWED.items() if _within(mod, layer)), None)
        if rule is None:
            continue
        for imp in _imports(path):
            if not any(_within(imp, a) for a in rule) and not _within(imp, mod):
                offenders.append(f"{mod} imports {imp}")
    assert offenders == []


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
    code = ("import sys, groundstation.protocol.payloads, groundstation.protocol.keys, "
            "groundstation.protocol.mavlink_codec, groundstation.protocol.tlog\n"
            "print(sorted(m for m in sys.modules if m.startswith(('groundstation.model', "
            "'groundstation.mission', 'groundstation.transport', 'zenoh'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         timeout=120).stdout.strip()
    assert out == "[]"


SPACES = ("swarm/", "sim/", "picture/")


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
    assert _key_literals(keys_py) == []  # keys.py composes them from SWARM, SIM, PICTURE
    offenders = [hit for p in _files(*SOURCES) if p != keys_py for hit in _key_literals(p)]
    assert offenders == []


def test_the_key_literal_finder_finds_what_it_looks_for(tmp_path):
    sample = tmp_path / "probe.py"
    sample.write_text('a = "swarm/x"\nb = f"sim/{a}"\nc = """picture/**"""\nd = "pictures"\n'
                      'e = "the swarm/ key"\n')
    assert [h.split(":")[1] for h in _key_literals(sample, tmp_path)] == ["1", "2", "3"]
