"""The folders are the dependency graph (docs/design.md, "Layout"): read every import of the
project with ``ast`` and fail on an arrow against the allowed direction, on an import circle, on
an import of the project's own modules inside a function that is not on the short list of
deliberate ones, and on any reference to files outside the repository."""

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: folder -> the package it is installed as (pyproject.toml's package-dir)
PACKAGES = {"swimbench": "swimbench", "optim": "swimbench.optim", "rl": "swimbench.rl",
            "bench": "swimbench.bench", "reports": "swimbench.reports"}
SUBPACKAGES = ("optim", "rl", "bench", "reports")
#: what each layer may import besides itself and the core
ALLOWED = {"core": set(), "optim": set(), "rl": set(), "bench": {"optim", "rl"},
           "reports": {"results-format"}, "cli": {"optim", "rl", "bench", "reports"}}
#: the results format: the two modules of bench that the report reads by
RESULTS_FORMAT = {"swimbench.bench.config", "swimbench.bench.layout"}
#: project imports deliberately inside functions (each says why where it stands): the learners
#: and the runner bring torch, the report matplotlib and rliable
DEFERRED = {("swimbench.cli", "swimbench.rl.runs"), ("swimbench.rl.cli", "swimbench.rl.runs"),
            ("swimbench.rl.cli", "swimbench.rl.train"),
            ("swimbench.bench.cli", "swimbench.bench.runner"),
            ("swimbench.reports.cli", "swimbench.reports.report"),
            ("swimbench.reports.cli", "swimbench.reports.markdown"),
            ("swimbench.scoring", "swimbench.rl.runs"),
            ("swimbench.scoring", "swimbench.rl.actions"),
            ("swimbench.scoring", "swimbench.rl.bgps"), ("swimbench", "swimbench.scoring"),
            ("swimbench.cli", "swimbench.seeding")}
#: the modules above every layer: the command line (and ``python -m swimbench``), ``swimbench
#: score`` and the seeding rule (which judges the report's verdicts and runs the bench)
TOP = ("swimbench.cli", "swimbench.__main__", "swimbench.scoring", "swimbench.seeding")


@functools.lru_cache(maxsize=None)
def modules() -> dict[str, Path]:
    """Every module of the project by its import name."""
    found = {}
    for folder, package in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            found[".".join([package, *parts])] = path
    return found


def imports(path: Path, module: str) -> list[tuple[str, bool]]:
    """(imported project module, inside a function?) for every import in the file. ``from P import
    name`` counts as an import of ``P.name`` when that is a module, else of ``P``."""
    known = modules()
    tree = ast.parse(path.read_text())
    out = []

    def visit(node, in_function: bool):
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                out.extend((a.name, in_function) for a in child.names if a.name in known)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                for a in child.names:
                    full = f"{child.module}.{a.name}"
                    if full in known:
                        out.append((full, in_function))
                    elif child.module in known:
                        out.append((child.module, in_function))
            visit(child, nested)

    visit(tree, False)
    return [(m, f) for m, f in out if m != module]


def layer(module: str) -> str:
    if module in TOP:
        return "cli"
    parts = module.split(".")
    if len(parts) > 1 and parts[1] in SUBPACKAGES:
        return parts[1]
    return "core"


def allowed(source: str, target: str) -> bool:
    src, dst = layer(source), layer(target)
    if dst in (src, "core") and target != "swimbench.cli":
        return True
    if source == "swimbench" and target == "swimbench.scoring":  # the package's lazy score()
        return True
    if source == "swimbench.__main__" and target == "swimbench.cli":  # python -m swimbench
        return True
    if "results-format" in ALLOWED[src] and target in RESULTS_FORMAT:
        return True
    return dst in ALLOWED[src]


def test_the_layer_rules_catch_a_wrong_arrow():
    """The rules themselves: each forbidden direction is refused (so the test below can fail)."""
    assert not allowed("swimbench.model", "swimbench.optim.problem")
    assert not allowed("swimbench.optim.fourier", "swimbench.rl.ppo")
    assert not allowed("swimbench.rl.train", "swimbench.bench.plan")
    assert not allowed("swimbench.reports.report", "swimbench.rl.ppo")
    assert not allowed("swimbench.reports.report", "swimbench.bench.runner")
    assert not allowed("swimbench.optim.cli", "swimbench.cli")
    assert allowed("swimbench.reports.results", "swimbench.bench.layout")
    assert allowed("swimbench.bench.jobs", "swimbench.optim")
    assert allowed("swimbench.cli", "swimbench.bench.cli")


def test_every_import_points_down_the_layers():
    wrong = [f"{source} -> {target}" for source, path in modules().items()
             for target, _ in imports(path, source) if not allowed(source, target)]
    assert not wrong, "imports against the layout:\n" + "\n".join(wrong)


def test_no_import_circles():
    """Module-level imports form a DAG (an import inside a function cannot hide a circle: those are
    included too). A package's ``__init__`` importing its own submodules is not a circle."""
    graph = {m: {t for t, _ in imports(p, m) if not m.startswith(t + ".")}
             for m, p in modules().items()}
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for nxt in graph.get(node, ()):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                pytest.fail("import circle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for m in graph:
        if m not in state:
            visit(m, [m])


def test_project_imports_stand_at_the_top_of_files():
    inner = {(source, target) for source, path in modules().items()
             for target, in_function in imports(path, source) if in_function}
    assert inner <= DEFERRED, f"imports inside functions: {sorted(inner - DEFERRED)}"


def test_the_project_stands_alone():
    """Nothing refers to files outside the repository (the brief it was specified from)."""
    offenders = []
    for path in ROOT.rglob("*"):
        if any(p in {".git", ".venv", "build", "results", "__pycache__", ".pytest_cache",
                     ".hypothesis"} or p.endswith(".egg-info") for p in path.parts):
            continue
        if path == Path(__file__).resolve():
            continue
        if path.is_file() and path.suffix in {".py", ".md", ".toml", ".txt", ".json", ""}:
            text = path.read_text(errors="replace")
            if "../shared" in text or "shared/DESIGN" in text or "DESIGN.md" in text:
                offenders.append(str(path.relative_to(ROOT)))
    assert not offenders, f"references outside the repository: {offenders}"
