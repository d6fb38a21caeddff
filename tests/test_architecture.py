"""The package's shape: no import cycle between modules or between packages (folders), imports one way
through the layers, small modules, and a light ``import acship``.

The graph is computed from the modules' own import statements with ``ast`` (imports inside
functions count too: a cycle is a cycle), not from what happens to be imported at run time.
"""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "acship"

#: layer of each top-level part; an import may only point to the same layer or a lower one.  Each part
#: holds one capability: the kernel's build (fused), files (io), the closed loop and its backends (engine),
#: TensorBoard (logging), training across episodes (training), statistics and comparison (analysis),
#: figures (viz), sweeps, the studies (studies.reproduce, studies.robustness).
LAYERS = {
    "_version": 0, "errors": 0, "registry": 0, "seeding": 0, "logs": 0,
    "config": 1,
    "plant": 2,
    "control": 3, "learning": 3, "estimation": 3,
    "fused": 4, "io": 4,
    "logging": 5,
    "engine": 6,
    "training": 7, "viz": 7,
    "analysis": 8,
    "sweeps": 9, "studies": 9, "bench": 9, "rl": 9, "apg": 9, "tuning": 9, "leaderboard": 9,
    "cli": 10,
    "api": 11, "__init__": 11, "__main__": 11,
}


def modules() -> dict[str, Path]:
    out = {}
    for p in PKG.rglob("*.py"):
        rel = p.relative_to(PKG.parent).with_suffix("")
        name = ".".join(rel.parts)
        out[name[: -len(".__init__")] if name.endswith(".__init__") else name] = p
    return out


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    is_pkg = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = name if is_pkg else name.rsplit(".", 1)[0]
            if node.level:
                parts = base.split(".")
                base = ".".join(parts[: len(parts) - (node.level - 1)])
                mod = base + ("." + node.module if node.module else "")
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        for t in targets:
            if t in known and t != name and not name.startswith(t + "."):  # a package's own parent is no edge
                out.add(t)
    return out


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {m: imports_of(m, p, set(mods)) for m, p in mods.items()}


def layer(module: str) -> int:
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else "__init__"
    assert top in LAYERS, f"{module}: place the new part {top!r} in a layer (tests/test_architecture.py)"
    return LAYERS[top]


def package_of(module: str, pkgs: set[str]) -> str:
    """The folder (package) a module lives in: acship.engine.runner -> acship.engine."""
    return module if module in pkgs else module.rsplit(".", 1)[0]


def package_graph() -> dict[str, set[str]]:
    """Edges between packages (folders): package P -> Q when a module of P imports one of Q."""
    mods = modules()
    pkgs = {m for m, p in mods.items() if p.name == "__init__.py"}
    out: dict[str, set[str]] = {p: set() for p in pkgs}
    for m, targets in graph().items():
        a = package_of(m, pkgs)
        for t in targets:
            b = package_of(t, pkgs)
            if a != b and not a.startswith(b + ".") and not b.startswith(a + "."):
                out[a].add(b)   # a package and its own subpackages are one place
    return out


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``g`` (the nodes in order, the first repeated at the end), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(g.get(m, ())):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state:
                found = visit(t)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(g):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_no_import_cycle_between_packages():
    cycle = find_cycle(package_graph())
    assert cycle is None, "package cycle: " + " -> ".join(cycle or [])


def test_the_package_cycle_check_can_fail():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    pg = package_graph()
    assert "acship.engine" in pg["acship.training"] and "acship.fused" in pg["acship.engine"]


def test_import_acship_and_help_do_not_import_the_rl_extra():
    """``import acship`` and ``acship --help`` import neither gymnasium nor stable-baselines3 (the
    env ids are registered at the first use of acship.rl; controller.kind = 'policy' is named
    lazily)."""
    import subprocess
    import sys

    code = ("import sys, contextlib, io\n"
            "import acship\n"
            "from acship.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n        main(['--help'])\n    except SystemExit:\n        pass\n"
            "from acship.control.base import CONTROLLERS\n"
            "assert 'policy' in CONTROLLERS.names()\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'gymnasium', 'stable_baselines3'}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=PKG.parent)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


def test_no_import_cycle():
    g = graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(g[m]):
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(t):] + [t]))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)


def test_imports_point_down_the_layers():
    bad = [f"{m} -> {t}" for m, ts in graph().items() for t in ts if layer(t) > layer(m)]
    assert not bad, "imports against the layer order of LAYERS:\n" + "\n".join(sorted(bad))


def test_the_graph_is_read_from_the_source():
    # a check that cannot fail is a defect: the known edges are there
    g = graph()
    assert "acship.learning.hdp" in g["acship.learning.fast"]
    assert "acship.config.checks" in g["acship.plant.cybership2"]
    assert layer("acship.cli.simulate") > layer("acship.engine.runner") > layer("acship.control.tdc")


def test_no_module_over_400_lines():
    big = {m: n for m, p in modules().items() if (n := len(p.read_text(encoding="utf-8").splitlines())) > 400}
    assert not big, f"modules over 400 lines (split them by job): {big}"


def test_library_modules_do_not_print():
    """Commands print; the library logs (acship.logs) or returns.  cli/ and the benchmark's
    worker protocol are the only places with print()."""
    allowed = ("acship.cli", "acship.bench", "acship.__main__", "acship.studies", "acship.sweeps")
    offenders = []
    for m, p in modules().items():
        if m.startswith(allowed):
            continue
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "print":
                offenders.append(f"{m}:{node.lineno}")
    assert not offenders, offenders


#: references to the workplace's files beside the checkout, which a user does not have (split so that
#: this file does not name them itself)
OUTSIDE = ("shared" + "/spec", ".." + "/shared", "ACTDC" + ".md")


def test_nothing_points_outside_the_repository():
    root = PKG.parent
    hits = []
    for p in [*root.glob("*.md"), *(root / "docs").rglob("*.md"), *PKG.rglob("*.py"), *(root / "research").rglob("*"),
              *(root / "examples").rglob("*"), *(root / "tests").rglob("*.py"), *(root / "scripts").rglob("*")]:
        if p.is_file() and p.suffix in (".md", ".py", ".toml", ".sh", ".txt"):
            text = p.read_text(encoding="utf-8", errors="replace")
            if any(bad in text for bad in OUTSIDE):
                hits.append(str(p.relative_to(root)))
    assert not hits, hits
