"""The package's rooms (docs/development.md): every import of warp_pf's own modules points down its layers,
no import cycle, one owner of HDF5 and of the trajectories' names, observables free of files and figures,
and modules of a readable length.

The layers below are docs/development.md's map, bottom first; a module may import its own layer's modules and
those of the layers below, never one above.  The walk reads every import (at the top of a file or inside a
function), so a cycle that only a late import would close is found too.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "warp_pf"

#: bottom first: (name, modules or packages (a trailing ".*": every module of that package))
LAYERS = [
    (
        "foundation",
        {"_version", "errors", "paths", "layout", "params", "geometry", "files", "energy", "turns", "progress"},
    ),
    ("observables", {"analysis", "analysis.*"}),
    ("engine", {"warp_runtime", "kernels", "simulator", "h5md"}),
    ("config", {"config", "config.*"}),
    ("identity and results", {"identity", "results"}),
    ("planning", {"resources", "plan", "cost_model"}),
    ("a batch", {"rows", "labels", "checkpoints", "segments", "finished", "batch", "tables"}),
    ("executors", {"executors", "dask_executor"}),
    ("reports", {"reports", "reports.*"}),
    (
        "command lines and the package's face",
        {"cli", "resumable", "sweep", "merge_output", "merge", "describe", "bench", "kernel_stats", "warp_pf"},
    ),
]
MAX_LINES = 450


def _modules() -> dict[str, Path]:
    """Dotted name (relative to warp_pf, "warp_pf" for the package itself) → file."""
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        parts = list(path.relative_to(PKG).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts) or "warp_pf"] = path
    return out


MODULES = _modules()


def _layer(mod: str) -> int:
    for k, (_, members) in enumerate(LAYERS):
        for m in members:
            if mod == m or (m.endswith(".*") and mod.startswith(m[:-1])):
                return k
    raise AssertionError(f"warp_pf/{mod}: in no layer of docs/development.md's map (add it to LAYERS and the docs)")


def _package(mod: str, path: Path) -> list[str]:
    """The package a module's relative imports start from."""
    parts = [] if mod == "warp_pf" else mod.split(".")
    return parts if path.name == "__init__.py" else parts[:-1]


def _imports(mod: str, path: Path) -> set[str]:
    """The warp_pf modules ``mod`` imports (top of the file or inside a function)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = _package(mod, path)[: len(_package(mod, path)) - node.level + 1]
            elif (node.module or "").split(".")[0] == "warp_pf":
                base = []
            else:
                continue
            target = base + [p for p in (node.module or "").split(".") if p and p != "warp_pf"]
            names = [".".join(target + [a.name]) for a in node.names]
            hits = [n for n in names if n in MODULES]  # `from . import config`: the module itself
            found |= set(hits) if hits else {".".join(target) or "warp_pf"}
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "warp_pf":
                    found.add(".".join(a.name.split(".")[1:]) or "warp_pf")
    resolved = set()
    for name in found:
        while name not in MODULES and "." in name:  # `from .config.sweep import Sweep` → config.sweep
            name = name.rsplit(".", 1)[0]
        assert name in MODULES, (mod, name)
        if name != mod:
            resolved.add(name)
    return resolved


GRAPH = {mod: _imports(mod, path) for mod, path in MODULES.items()}


def test_every_import_points_down_the_layers():
    upward = [
        f"warp_pf/{m} ({LAYERS[_layer(m)][0]}) imports {t} ({LAYERS[_layer(t)][0]})"
        for m, targets in GRAPH.items()
        for t in sorted(targets)
        if _layer(t) > _layer(m)
    ]
    assert not upward, "\n".join(upward)


def test_no_import_cycles():
    state: dict[str, int] = {}  # 1 on the path, 2 done
    cycles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for t in sorted(GRAPH[m]):
            if state.get(t) == 1:
                cycles.append(" → ".join(path[path.index(t) :] + [m, t]) if t in path else f"{m} → {t}")
            elif t not in state:
                visit(t, path + [m])
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m, [])
    assert not cycles, cycles


def test_the_walk_sees_a_known_import_and_a_package_import():
    # the walk itself: the run loop imports the checkpoints, the sweep the package `config` and the figures
    assert "checkpoints" in GRAPH["batch"] and {"config", "reports.figures"} <= GRAPH["sweep"]
    assert GRAPH["analysis.phases"] == {"analysis.stats"}


def _imported_top_modules(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_one_owner_of_hdf5_and_of_the_trajectory_names():
    """Only the results directory's owner and the H5MD format open HDF5 files or glob the trajectories."""
    owners = {"results", "h5md"}
    for mod, path in MODULES.items():
        if mod in owners:
            continue
        assert "h5py" not in _imported_top_modules(path), f"warp_pf/{mod} imports h5py"
        assert not re.search(r"glob\([^)]*batch_\*", path.read_text()), f"warp_pf/{mod} globs the batches' files"


def test_observables_have_no_files_figures_or_command_line():
    for mod, path in MODULES.items():
        if mod == "analysis" or mod.startswith("analysis."):
            bad = _imported_top_modules(path) & {"matplotlib", "argparse", "h5py", "tomllib", "json"}
            assert not bad, (mod, bad)
            assert "open(" not in path.read_text().replace("np.open", ""), mod


def test_modules_are_short_or_say_why():
    """A module longer than MAX_LINES is named, with its reason, in docs/development.md."""
    doc = (ROOT / "docs" / "development.md").read_text()
    long = {mod: len(path.read_text().splitlines()) for mod, path in MODULES.items()}
    unexplained = [
        f"{path.relative_to(ROOT)} ({long[mod]} lines)"
        for mod, path in MODULES.items()
        if long[mod] > MAX_LINES and f"`{path.relative_to(ROOT)}`" not in doc.split("## Longer modules", 1)[-1]
    ]
    assert not unexplained, unexplained


def test_the_command_lines_shared_parts_import_no_numpy():
    """``python -m warp_pf.sweep`` and ``merge`` install their SIGTERM handler from warp_pf.cli before their other
    imports, so that module (and what it imports) must load without NumPy, pandas, h5py or Warp."""
    import subprocess
    import sys

    heavy = ("numpy", "pandas", "h5py", "warp")
    code = f"import sys, warp_pf.cli; print([m for m in {heavy!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    assert out.strip() == "[]", out
    for cmd in ("sweep", "merge"):  # and each installs the handler before its other imports
        text = (PKG / f"{cmd}.py").read_text()
        assert text.index("exit_early_on_sigterm(") < text.index("\nimport argparse"), cmd
