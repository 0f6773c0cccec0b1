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
    "_version": 0,
    "errors": 0,
    "outcomes": 0,
    "model": 1,
    "schema": 1,  # schema: declarations of results, derived fields, initial conditions
    "integrate": 2,
    "runtime": 2,  # runtime: configure(), reading integrate/xla_cpu.py
    "batch": 3,
    "programs": 3,  # programs: the engine's compiled programs, exported
    "simulation": 4,
    "io": 4,  # io writes/reads files; it knows nothing of sweeps
    "sweep": 5,
    "plot": 5,
    "basins": 5,
    "cli": 6,
    "": 6,  # "": the package's __init__ (re-exports of the API)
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
                base = base[: len(base) - (node.level - 1)]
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
    assert "suitcase_jax.sweep.config" in g["suitcase_jax.cli.run"]
    assert "suitcase_jax.plot.explore" in g["suitcase_jax.cli.simulate"]  # inside a function


# The lane row's layout is the engine package's (batch/, integrate/): elsewhere a lane's state
# is a `batch.LaneState` (its results, history, time, state, distance, interpolation).
ENGINE = ("suitcase_jax.batch", "suitcase_jax.integrate")
LANE_LAYOUT = "suitcase_jax.integrate.lanes"
RAW_ROW_NAMES = {
    "lane_columns",
    "lane_width",
    "const_width",
    "prepare_rows",
    "run_rows",
    "results_from_rows",
    "set_state",
    "record_program",
    "RESULT_FIELDS",
}


def lane_layout_uses(path: Path) -> list[str]:
    """What ``path`` uses of the lane layout: imports of integrate.lanes, and the raw-row names
    of the batch package imported or read as ``batch.<name>``."""
    mod = module_name(path)
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    out: list[str] = []
    if LANE_LAYOUT in imports_of(path):
        out.append(f"imports {LANE_LAYOUT}")
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.ImportFrom)
            and node.module
            and node.module.split(".")[-1] == "batch"
        ):
            out += [f"imports batch.{a.name}" for a in node.names if a.name in RAW_ROW_NAMES]
        elif (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id == "batch"
            and node.attr in RAW_ROW_NAMES
        ):
            out.append(f"reads batch.{node.attr}")
    return [f"{mod}: {u}" for u in out]


def test_only_the_engine_package_knows_the_lane_layout():
    bad = [
        u
        for p in sorted(ROOT.rglob("*.py"))
        if not module_name(p).startswith(ENGINE)
        for u in lane_layout_uses(p)
    ]
    assert not bad, "the lane layout used outside the engine package:\n  " + "\n  ".join(bad)


def test_the_lane_layout_check_can_fail(tmp_path, monkeypatch):
    """The check sees each kind of use (a planted module of the basins layer)."""
    planted = ROOT / "basins" / "_planted_lane_use.py"
    src = (
        "from ..integrate.lanes import lane_columns\n"
        "from ..batch import prepare_rows, LaneState\n"
        "from .. import batch\n"
        "x = batch.run_rows\n"
    )
    monkeypatch.setattr(
        Path,
        "read_text",
        lambda self, **k: (
            src if self == planted else Path.read_bytes(self).decode(k.get("encoding", "utf-8"))
        ),
    )
    uses = lane_layout_uses(planted)
    assert uses == [
        "suitcase_jax.basins._planted_lane_use: " + u
        for u in (f"imports {LANE_LAYOUT}", "imports batch.prepare_rows", "reads batch.run_rows")
    ], uses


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
        assert not re.search(r"--xla_|xla_cpu_\w+=|xla_backend_extra", src), (
            f"{rel} names an XLA flag (they belong in {SEAM.name})"
        )
        assert not re.search(r"""environ\[\s*["']XLA_FLAGS["']\s*\]\s*=""", src), (
            f"{rel} writes XLA_FLAGS"
        )


def test_the_model_holds_no_compiler_hints():
    import re

    for path in sorted((ROOT / "model").rglob("*.py")):
        src = path.read_text(encoding="utf-8")
        for pat in (
            r"keep",
            r"\.one\b",
            r"xla_cpu",
            "optimization_barrier",
            "device_put",
            "SMALL_BYTES",
            "jax.config",
            "XLA_FLAGS",
        ):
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


# ------------------------------------------------------------------ the engine pages' code names
# docs/engine.md and docs/performance.md describe the engine in the present tense, so every code
# name they cite must exist (issue 28: the old performance.md named `device_programs`,
# `TAIL_BLOCKS`, `_export_cache.py` long after they were gone; its history is now
# docs/performance-log.md, which this check does not read).  What counts as a code name:
#
# - inline code (`...`, outside fenced blocks) without whitespace that starts with a letter, `_`,
#   `.`, `~`, `$` or `-` and either contains `.`, `/`, `_` or `(`, starts with a capital letter,
#   or starts with `--` (single letters and plain lowercase words, e.g. `slow`, are prose);
#   `X(...)` and `X[...]` count as `X`, `name=value` as `name`;
# - `path: name, name` (docs/model.md's form) and `path::test_name`: the file and each name;
# - a span with whitespace is prose or a command line: only its path-like words are checked;
# - in fenced blocks, `python benchmarks/X.py --flag ...` and `suitcase-jax CMD --flag ...`
#   lines: the script or sweep files exist, and each --flag is in X's (the CLI's) source;
# - Markdown links to repository files (and their #anchors, GitHub's heading slugs).
#
# How a name resolves: a path (with `/` or a file extension) is a file or folder of the
# repository, of suitcase_jax/ or of tests/ (names outside it: `~/`, `/tmp`, `../`, `$VAR` are not
# checked); a dotted name is an attribute, found by importing: its first part a package module
# (by its last name: `stepper`, `xla_cpu`, `batch`), a name defined in one (`Carry.t`), an alias
# (`sj`, `jnp`, `np`, `lax`) or a library (THIRD_PARTY); a single name is defined (def, class,
# assignment, field) in suitcase_jax/, benchmarks/ or tests/, or, for the names the code reads
# as strings (environment variables, JAX options, result fields), occurs as a word in a
# string literal of that source, or is a name of jax, jax.lax or jax.numpy (`fori_loop`);
# `--xla_...` flags are in the compiler seam, other flags in a benchmark's or the CLI's source.
# PROSE_IN_BACKTICKS lists the few backticked words that are not code.
ENGINE_PAGES = ("docs/engine.md", "docs/performance.md")
PROSE_IN_BACKTICKS = frozenset(
    {
        "suitcase-jax",  # the console script (pyproject.toml [project.scripts])
    }
)
ALIASES = {"sj": "suitcase_jax", "jnp": "jax.numpy", "np": "numpy", "lax": "jax.lax"}
THIRD_PARTY = ("jax", "jaxlib", "numpy", "os", "dask", "xarray", "h5py", "scipy", "threading")
_EXTENSIONS = (".py", ".md", ".toml", ".npz", ".h5", ".ipynb", ".json", ".cfg", ".txt", ".png")


def _defined_names() -> dict[str, list[str]]:
    """name -> the package modules (dotted) that define it, and the names of benchmarks/ and
    tests/ (under the pseudo-modules 'benchmarks' and 'tests')."""
    repo = ROOT.parent
    out: dict[str, list[str]] = {}
    files = [(module_name(p), p) for p in sorted(ROOT.rglob("*.py"))]
    files += [(d, p) for d in ("benchmarks", "tests") for p in sorted((repo / d).glob("*.py"))]
    for mod, path in files:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names = [node.name]
            elif isinstance(node, ast.Assign):
                names = [t.id for t in node.targets if isinstance(t, ast.Name)]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                names = [node.target.id]
            for n in names:
                out.setdefault(n, []).append(mod)
    return out


def _source_words() -> set[str]:
    """The words of the string literals (not docstrings, not comments) in suitcase_jax/,
    benchmarks/ and tests/: the names the code reads as strings."""
    import re

    repo = ROOT.parent
    words: set[str] = set()
    for d in (ROOT, repo / "benchmarks", repo / "tests"):
        for p in d.rglob("*.py"):
            if p.resolve() == Path(__file__).resolve():
                continue  # this file's planted names do not count
            tree = ast.parse(p.read_text(encoding="utf-8"))
            docs = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Expr)}
            for n in ast.walk(tree):
                if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs:
                    words.update(re.findall(r"[A-Za-z_]\w*", n.value))
    return words


def _module_by_last_name() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for p in ROOT.rglob("*.py"):
        mod = module_name(p)
        out.setdefault(mod.rpartition(".")[2], []).append(mod)
        if mod.startswith(PKG + "."):
            out.setdefault(mod[len(PKG) + 1 :], []).append(mod)  # integrate.stepper
    # a last name several modules share (`programs`: suitcase_jax.programs, batch.programs)
    # resolves if it resolves in any of them
    return {k: sorted(set(v)) for k, v in out.items()}


def _has_attr(obj, name: str):
    """(found, value) of obj.name, dataclass fields without defaults included."""
    if hasattr(obj, name):
        return True, getattr(obj, name)
    fields = getattr(obj, "__dataclass_fields__", {})
    return (name in fields), None


def _attr_chain(obj, parts) -> bool:
    for part in parts:
        found, obj = _has_attr(obj, part)
        if not found:
            return False
        if obj is None:
            return part == parts[-1]
    return True


def _import(name: str):
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError:
        return None


class _Resolver:
    def __init__(self):
        self.repo = ROOT.parent
        self.defined = _defined_names()
        self.words = _source_words()
        self.modules = _module_by_last_name()
        self.seam = SEAM.read_text(encoding="utf-8")

    def path(self, p: str) -> bool:
        p = p.rstrip("/")
        if p.startswith(("~", "/", "../", "$", "http")):
            return True  # outside the repository: not checked
        if "/" not in p and p.endswith(".py"):  # a file by its name: `lanes.py`, `conftest.py`
            return any(
                any(d.rglob(p)) for d in (ROOT, self.repo / "tests", self.repo / "benchmarks")
            )
        return any((base / p).exists() for base in (self.repo, ROOT, self.repo / "tests"))

    def dotted(self, name: str) -> bool:
        head, *rest = name.split(".")
        head = ALIASES.get(head, head)
        candidates = []
        if head.split(".")[0] in THIRD_PARTY + (PKG,):
            candidates.append((head, rest))
        for mod in self.modules.get(name.split(".")[0], []):
            candidates.append((mod, name.split(".")[1:]))
        if "." in name:
            for mod in self.modules.get(".".join(name.split(".")[:2]), []):
                candidates.append((mod, name.split(".")[2:]))
        for mod in self.defined.get(head, []):
            if mod not in ("benchmarks", "tests"):
                candidates.append((mod, [head, *rest]))
        for mod, parts in candidates:
            # the longest importable module prefix, then attributes
            parts = list(parts)
            while True:
                m = _import(mod)
                if m is not None and _attr_chain(m, parts):
                    return True
                if not parts or m is None:
                    break
                mod, parts = f"{mod}.{parts[0]}", parts[1:]
        return False

    def single(self, name: str) -> bool:
        # a capitalised name must be defined; a name the code reads as a string (an environment
        # variable, a JAX option, a result field) may occur as a word
        if name in self.defined or (
            (name.isupper() or name[0].islower()) and "_" in name and name in self.words
        ):
            return True
        return any(self.dotted(f"{lib}.{name}") for lib in ("jax", "lax", "jnp"))  # `fori_loop`

    def flag(self, flag: str, sources=()) -> bool:
        name = flag.split("=")[0]
        if name.startswith("--xla_"):
            return name in self.seam
        texts = sources or [
            p for d in ("benchmarks", "suitcase_jax/cli") for p in (self.repo / d).rglob("*.py")
        ]
        return any(f'"{name}"' in p.read_text(encoding="utf-8") for p in texts)

    def code(self, span: str) -> str | None:
        """None if `span` resolves (or is not a code name), else what is missing."""
        import re

        span = span.strip()
        if span in PROSE_IN_BACKTICKS:
            return None
        m = re.fullmatch(r"([\w./-]+\.\w+)\s*(::|:)\s*(.+)", span)
        if m and "/" in m.group(1):
            path = m.group(1)
            if not self.path(path):
                return f"no file {path}"
            src = self._file(path)
            tree = ast.parse(src) if path.endswith(".py") else None
            for n in (x.strip().strip("`").rstrip("()") for x in m.group(3).split(",")):
                if not n:
                    continue
                ok = (
                    tree is not None
                    and any(
                        getattr(node, "name", None) == n.split(".")[0]
                        or (
                            isinstance(node, ast.Assign)
                            and any(isinstance(t, ast.Name) and t.id == n for t in node.targets)
                        )
                        for node in ast.walk(tree)
                    )
                ) or bool(re.search(rf"\b{re.escape(n)}\b", src))
                if not ok:
                    return f"{path} defines no {n}"
            return None
        if re.search(r"\s", span):
            for word in re.findall(r"(?<![\w.~/$-])((?:[\w.-]+/)+[\w.-]*\w)", span):
                if word.endswith(_EXTENSIONS) and not self.path(word):
                    return f"no file {word}"
            return None
        if not re.match(r"[A-Za-z_.~$-]", span):
            return None  # a number, an operator ...
        if span.startswith("--"):
            return None if self.flag(span) else f"no flag {span.split('=')[0]}"
        name = re.split(r"[(\[]", span, maxsplit=1)[0]
        if "/" in name or name.endswith(_EXTENSIONS):
            return None if self.path(name) else f"no file {name}"
        name = name.split("=")[0]
        if not name or name.startswith((".", "-", "~", "$")):
            return None
        is_code = "." in name or "_" in name or "(" in span or name[0].isupper()
        if not is_code or len(name) < 2 or not re.fullmatch(r"[A-Za-z_][\w.]*", name):
            return None
        if "." in name:
            return None if self.dotted(name) else f"no attribute {name}"
        return None if self.single(name) else f"no name {name}"

    def _file(self, path: str) -> str:
        for base in (self.repo, ROOT, self.repo / "tests"):
            if (base / path).is_file():
                return (base / path).read_text(encoding="utf-8")
        return ""

    def command(self, line: str) -> str | None:
        """A fenced block's line: `python benchmarks/X.py --flag` or `suitcase-jax CMD --flag`."""
        import re

        for path in re.findall(r"(?<![\w./-])((?:benchmarks|sweeps|tests|docs)/[\w./-]+)", line):
            if not self.path(path):
                return f"no file {path}"
        script = re.search(r"python\s+(benchmarks/[\w.-]+\.py)", line)
        sources = (
            [self.repo / script.group(1)]
            if script
            else list((ROOT / "cli").rglob("*.py"))
            if re.search(r"suitcase-jax\s", line)
            else None
        )
        if sources:
            for flag in re.findall(r"(?<![\w-])(--[a-z][\w-]*)", line):
                if not self.flag(flag, sources):
                    return f"no flag {flag} in {'/'.join(sources[0].parts[-2:])}"
        return None

    def link(self, page: Path, target: str) -> str | None:
        import re

        if re.match(r"\w+:", target):
            return None  # http:, mailto: ...
        path, _, anchor = target.partition("#")
        f = (page.parent / path).resolve() if path else page
        if not f.exists():
            return f"link to {path}, which is not in the repository"
        if anchor and f.suffix == ".md":
            slugs = {
                re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
                for h in re.findall(r"^#+\s+(.*)$", f.read_text(encoding="utf-8"), re.MULTILINE)
            }
            if anchor not in slugs:
                return f"link to {target}: no such heading"
        return None


def unresolved_code_names(page: Path, text: str | None = None) -> list[str]:
    """Every code name of a page (the convention above) that does not resolve, with its line."""
    import re

    text = page.read_text(encoding="utf-8") if text is None else text
    res = _Resolver()
    problems, fenced = [], False
    lines = text.split("\n")
    for no, line in enumerate(lines, 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if fenced:
            whole = line
            k = no
            while whole.rstrip().endswith("\\") and k < len(lines):  # continued commands
                whole = whole.rstrip()[:-1] + " " + lines[k]
                k += 1
            why = res.command(whole)
            if why:
                problems.append(f"{page.name}:{no}: {why}")
            continue
        for span in re.findall(r"(?<!`)`([^`]+)`(?!`)", line):
            why = res.code(span)
            if why:
                problems.append(f"{page.name}:{no}: `{span}`: {why}")
        for target in re.findall(r"\]\(([^)\s]+)\)", line):
            why = res.link(page, target)
            if why:
                problems.append(f"{page.name}:{no}: {why}")
    return problems


def test_the_engine_pages_cite_only_code_that_exists():
    """Every code name in docs/engine.md and docs/performance.md resolves (the convention
    above); and the resolver fails on names that do not exist (a planted page)."""
    repo = ROOT.parent
    for page in ENGINE_PAGES:
        problems = unresolved_code_names(repo / page)
        assert not problems, "\n".join(problems)


def test_the_code_name_resolver_can_fail():
    """Each kind of code name that does not resolve is reported (a planted page), and names
    that exist are not."""
    repo = ROOT.parent
    planted = (
        "`stepper.no_such_stage` `integrate/nothing.py` `NoSuchRecord` `TAIL_BLOCKS`\n"
        "`tests/test_runtime.py::test_nope` `--xla_cpu_no_such_flag`\n"
        "[gone](no_such_page.md) [here](engine.md#no-such-heading)\n"
        "```\npython benchmarks/map_speed.py --no-such-option\n```\n"
        "`xla_cpu.FLAGS` `stepper.complete_step` `Carry.t` `sj.configure` `jax.export`\n"
        "`XLA_FLAGS` `jax_enable_x64` `tests/test_runtime.py::test_user_choices_win`\n"
    )
    found = unresolved_code_names(repo / "docs" / "engine.md", planted)
    expected = [
        "no_such_stage",
        "integrate/nothing.py",
        "NoSuchRecord",
        "TAIL_BLOCKS",
        "test_nope",
        "--xla_cpu_no_such_flag",
        "no_such_page.md",
        "no-such-heading",
        "--no-such-option",
    ]
    assert len(found) == len(expected), "\n".join(found)
    for name, line in zip(expected, found):
        assert name in line, (name, line)
    assert not any(":7:" in f or ":8:" in f for f in found), found  # the names that exist


# ------------------------------------------------------------------ records built by keyword
KEYWORD_FIELDS = 4  # a record with more fields than this is built by keyword (issue 28)


def _records(trees) -> dict[str, int]:
    """Name -> number of fields of every NamedTuple / dataclass the sources define."""
    out: dict[str, int] = {}
    for tree in trees:
        for node in ast.walk(tree):
            if not isinstance(node, ast.ClassDef):
                continue
            bases = [ast.unparse(b) for b in node.bases]
            decos = [ast.unparse(d) for d in node.decorator_list]
            if any("NamedTuple" in b for b in bases) or any("dataclass" in d for d in decos):
                out[node.name] = sum(isinstance(s, ast.AnnAssign) for s in node.body)
    return out


def _package_bindings(tree) -> tuple[set[str], set[str]]:
    """(names bound to the package's own classes, names bound to its modules) in one module:
    its class definitions, `from .x import Name`, `from . import mod`, `import suitcase_jax.x
    as y` (a third-party class of the same name, e.g. xarray's Variable, is not a record)."""
    names, modules = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.ImportFrom) and (
            node.level > 0 or (node.module or "").startswith(PKG)
        ):
            for a in node.names:
                (names if a.name[:1].isupper() else modules).add(a.asname or a.name)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith(PKG):
                    modules.add(a.asname or a.name.split(".")[0])
    return names, modules


def positional_records(sources: dict[str, str]) -> list[str]:
    """'path:line Name(n positional)' for every construction of one of the package's records
    of more than KEYWORD_FIELDS fields with positional arguments (`Name(...)`, `mod.Name(...)`)."""
    trees = {path: ast.parse(src) for path, src in sources.items()}
    records = {k: n for k, n in _records(trees.values()).items() if n > KEYWORD_FIELDS}
    bad = []
    for path, tree in trees.items():
        names, modules = _package_bindings(tree)
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call) or not node.args:
                continue
            f = node.func
            if isinstance(f, ast.Name) and f.id in names:
                name = f.id
            elif (
                isinstance(f, ast.Attribute)
                and isinstance(f.value, ast.Name)
                and f.value.id in modules
            ):
                name = f.attr
            else:
                continue
            if name in records:
                bad.append(f"{path}:{node.lineno} {name}({len(node.args)} positional)")
    return sorted(bad)


def test_records_of_more_than_four_fields_are_built_by_keyword():
    sources = {
        str(p.relative_to(ROOT.parent)): p.read_text(encoding="utf-8")
        for p in sorted(ROOT.rglob("*.py"))
    }
    bad = positional_records(sources)
    assert not bad, "build these records by keyword:\n" + "\n".join(bad)


def test_the_keyword_check_can_fail():
    src = (
        "from typing import NamedTuple\n"
        "class R(NamedTuple):\n    a: int\n    b: int\n    c: int\n    d: int\n    e: int\n"
        "class S(NamedTuple):\n    a: int\n"
        "r = R(1, 2, 3, d=4, e=5)\nok = R(a=1, b=2, c=3, d=4, e=5)\ns = S(1)\n"
        "import xarray as xr\nv = xr.R(1, 2)\n"
    )
    assert positional_records({"planted.py": src}) == ["planted.py:10 R(3 positional)"]
