"""The package's imports run one way: each module imports only from its own layer or below, and
no import circle exists (docs/model.md, "Layers").

Imports are read with `ast` from the source, so lazy imports inside functions count as much as
top-level ones; nothing is imported or run.  Run as a script it prints the graph's upward arrows
and circles (``python tests/test_structure.py``).
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

PKG = "suitcase_jax"
ROOT = Path(__file__).resolve().parent.parent / PKG

# Rank of each layer (a module may import from its rank or lower).  The first name component
# under the package decides the layer; new subpackages must be placed here.
LAYERS: dict[str, int] = {
    "_version": 0, "errors": 0, "outcomes": 0,
    "model": 1, "schema": 1,     # schema: declarations of results, derived fields, initial conditions
    "integrate": 2, "runtime": 2,    # runtime: configure(), reading integrate/xla_cpu.py
    "batch": 3, "programs": 3,   # programs: the engine's compiled programs, exported
    "simulation": 4, "io": 4,    # io writes/reads files; it knows nothing of sweeps
    "sweep": 5, "plot": 5, "basins": 5,
    "cli": 6, "": 6,             # "": the package's __init__ (lazy re-exports of the API)
}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_package(mod: str) -> bool:
    return (ROOT.parent / Path(*mod.split(".")) / "__init__.py").exists()


def _exists(mod: str) -> bool:
    p = ROOT.parent / Path(*mod.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def imports_of(path: Path) -> set[str]:
    """The package modules that ``path`` imports (anywhere in the file)."""
    mod = module_name(path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == PKG)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != PKG:
                continue
            # `from pkg import sub` imports the submodule sub; `from mod import name` imports mod
            subs = [f"{target}.{a.name}" for a in node.names if _exists(f"{target}.{a.name}")]
            if subs and _is_package(target):
                out.update(subs)
                if len(subs) < len(node.names):
                    out.add(target)
            else:
                out.add(target)
    out.discard(mod)
    return out


def graph() -> dict[str, set[str]]:
    return {module_name(p): imports_of(p) for p in sorted(ROOT.rglob("*.py"))}


def layer(mod: str) -> int:
    parts = mod.split(".")
    key = parts[1] if len(parts) > 1 else ""
    if key not in LAYERS:
        raise AssertionError(f"{mod}: its layer {key!r} is not in tests/test_structure.py LAYERS")
    return LAYERS[key]


def upward_arrows(g: dict[str, set[str]]) -> list[tuple[str, str]]:
    return sorted((a, b) for a, bs in g.items() for b in bs if layer(b) > layer(a))


def circles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_every_module_has_a_layer():
    for mod in graph():
        layer(mod)


def test_imports_point_down_only():
    up = upward_arrows(graph())
    assert not up, "imports running up the layers:\n" + "\n".join(f"  {a} -> {b}" for a, b in up)


def test_no_import_circle():
    c = circles(graph())
    assert not c, "import circles:\n" + "\n".join("  " + " <-> ".join(x) for x in c)


def test_the_parser_sees_lazy_and_relative_imports():
    # the checker itself: an import inside a function and `from .. import x` both count
    g = graph()
    assert "suitcase_jax.model.params" in g["suitcase_jax.sweep.config"]
    assert "suitcase_jax.sweep.config" in g["suitcase_jax.cli.run"]  # imported inside a function


# The lane row's layout is the engine package's (batch/, integrate/): elsewhere a lane's state
# is a `batch.LaneState` (its results, history, time, state, distance, interpolation).
ENGINE = ("suitcase_jax.batch", "suitcase_jax.integrate")
LANE_LAYOUT = "suitcase_jax.integrate.lanes"
RAW_ROW_NAMES = {"lane_columns", "lane_width", "const_width", "prepare_rows", "run_rows",
                 "results_from_rows", "set_state", "record_program", "RESULT_FIELDS"}


def lane_layout_uses(path: Path) -> list[str]:
    """What ``path`` uses of the lane layout: imports of integrate.lanes, and the raw-row names
    of the batch package imported or read as ``batch.<name>``."""
    mod = module_name(path)
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    out: list[str] = []
    if LANE_LAYOUT in imports_of(path):
        out.append(f"imports {LANE_LAYOUT}")
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and \
                node.module.split(".")[-1] == "batch":
            out += [f"imports batch.{a.name}" for a in node.names if a.name in RAW_ROW_NAMES]
        elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
              and node.value.id == "batch" and node.attr in RAW_ROW_NAMES):
            out.append(f"reads batch.{node.attr}")
    return [f"{mod}: {u}" for u in out]


def test_only_the_engine_package_knows_the_lane_layout():
    bad = [u for p in sorted(ROOT.rglob("*.py")) if not module_name(p).startswith(ENGINE)
           for u in lane_layout_uses(p)]
    assert not bad, "the lane layout used outside the engine package:\n  " + "\n  ".join(bad)


def test_the_lane_layout_check_can_fail(tmp_path, monkeypatch):
    """The check sees each kind of use (a planted module of the basins layer)."""
    planted = ROOT / "basins" / "_planted_lane_use.py"
    src = ("from ..integrate.lanes import lane_columns\n"
           "from ..batch import prepare_rows, LaneState\n"
           "from .. import batch\n"
           "x = batch.run_rows\n")
    monkeypatch.setattr(Path, "read_text", lambda self, **k: src if self == planted
                        else Path.read_bytes(self).decode(k.get("encoding", "utf-8")))
    uses = lane_layout_uses(planted)
    assert uses == ["suitcase_jax.basins._planted_lane_use: " + u for u in
                    (f"imports {LANE_LAYOUT}", "imports batch.prepare_rows",
                     "reads batch.run_rows")], uses

if __name__ == "__main__":
    g = graph()
    up, c = upward_arrows(g), circles(g)
    print(f"{len(g)} modules, {sum(map(len, g.values()))} arrows")
    print(f"arrows up: {len(up)}")
    for a, b in up:
        print(f"  {a} -> {b}")
    print(f"circles: {len(c)}")
    for x in c:
        print("  " + " <-> ".join(x))
    sys.exit(1 if up or c else 0)


def _code_refs(text: str):
    """(path, [names]) of every `path.py` or `path.py: name, name` in a page's backticks."""
    import re

    for m in re.finditer(r"`([\w/]+\.py)(?::\s*([^`]+))?`", text):
        names = [n.strip().rstrip("*").strip() for n in (m.group(2) or "").split(",")]
        yield m.group(1), [n for n in names if n]


def _resolve(path: str) -> Path | None:
    repo = ROOT.parent
    for base in (repo, ROOT):
        if (base / path).is_file():
            return base / path
    return None


def test_model_doc_points_into_the_repository():
    """docs/model.md stands alone: every code reference names a file of this repository and
    names defined in it, and no citation points outside (the old external MODEL.md)."""
    import re

    repo = ROOT.parent
    text = (repo / "docs" / "model.md").read_text(encoding="utf-8")
    refs = list(_code_refs(text))
    assert len(refs) > 30
    for path, names in refs:
        f = _resolve(path)
        assert f is not None, f"docs/model.md cites {path}, which is not in the repository"
        src = f.read_text(encoding="utf-8")
        for n in names:
            n = n.replace("`", "")
            stem = n[:-1] if n.endswith("*") else n
            assert re.search(rf"\b{re.escape(stem.rstrip('_'))}", src), f"{path} has no {n!r}"
    for f in [*ROOT.rglob("*.py"), *(repo / "docs").glob("*.md"), repo / "README.md"]:
        assert "MODEL.md" not in f.read_text(encoding="utf-8"), f"{f} cites MODEL.md"
    for n in range(1, 8):  # the numbering the citations use
        assert re.search(rf"^## {n}\. ", text, re.M), f"docs/model.md has no section {n}"


SEAM = ROOT / "integrate" / "xla_cpu.py"


def _sources():
    return [(p, p.read_text(encoding="utf-8")) for p in sorted(ROOT.rglob("*.py"))]


def test_xla_flags_are_written_in_one_place():
    """Only the compiler seam names XLA flags or options, and only it writes XLA_FLAGS; the
    model knows nothing of the compiler (docs/engine.md, "The compiler seam")."""
    import re

    for path, src in _sources():
        if path == SEAM:
            continue
        rel = path.relative_to(ROOT.parent)
        assert not re.search(r"--xla_|xla_cpu_\w+=|xla_backend_extra", src), \
            f"{rel} names an XLA flag (they belong in {SEAM.name})"
        assert not re.search(r"""environ\[\s*["']XLA_FLAGS["']\s*\]\s*=""", src), \
            f"{rel} writes XLA_FLAGS"


def test_the_model_holds_no_compiler_hints():
    import re

    for path in sorted((ROOT / "model").rglob("*.py")):
        src = path.read_text(encoding="utf-8")
        for pat in (r"keep", r"\.one\b", r"xla_cpu", "optimization_barrier", "device_put",
                    "SMALL_BYTES", "jax.config", "XLA_FLAGS"):
            assert not re.search(pat, src), f"{path.relative_to(ROOT.parent)}: {pat}"


def test_compiler_tricks_come_from_the_seam():
    """The trace-time tricks are the seam's functions: the integrator asks for them."""
    import re

    for path, src in _sources():
        if path == SEAM:
            continue
        rel = path.relative_to(ROOT.parent)
        assert not re.search(r"^\s*SMALL_BYTES\s*=|^\s*HOIST_BYTES\s*=", src, re.M), rel
        assert "lax.sort(jnp.stack" not in src, f"{rel}: the hoisting sort lives in the seam"


def test_the_seam_checks_can_fail(tmp_path):
    """The checks above see what they look for (a planted flag and a planted write)."""
    import re

    planted = 'os.environ["XLA_FLAGS"] = "--xla_cpu_max_isa=AVX"'
    assert re.search(r"--xla_|xla_cpu_\w+=", planted)
    assert re.search(r"""environ\[\s*["']XLA_FLAGS["']\s*\]\s*=""", planted)
