"""The documentation holds together: links resolve, no project-history references, a short README,
docstrings on the public API.

Run as a script (``python tests/test_docs.py``) it also prints the count of public names without a
docstring over the whole package.
"""

from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "acship"

#: the user-facing markdown: README.md and docs/ (CHANGELOG.md is where the history goes)
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: doc files that the README's map names and that are written beside the engine and the kernel; a link to one
#: of them is checked once the file exists
NOT_YET_IN_TREE = {"docs/ENGINE.md", "docs/KERNEL.md", "docs/KERNEL_ABI.md"}

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
CODE_SPAN = re.compile(r"`([^`\n]+)`")
#: a code span that names a file or folder of the repository, relative to its root
REPO_PATH = re.compile(r"(?:acship|tests|scripts|research|examples|docs|\.ci)/[\w./+-]*")
HISTORY = re.compile(r"\bissues? ?#?\d+", re.I)


def _links(text: str) -> list[str]:
    return [m.group(1) for m in LINK.finditer(text)]


def _repo_paths(text: str) -> list[str]:
    """Code spans that are exactly a repository path (no placeholders, globs or options)."""
    out = []
    for m in CODE_SPAN.finditer(text):
        span = m.group(1).strip()
        if REPO_PATH.fullmatch(span) and not re.search(r"[*{}<>]|NNNN|-v\d+$", span):   # -vN: a Gymnasium id
            out.append(span)
    return out


def test_links_and_named_paths_resolve():
    """Every relative link (and image) of README.md and docs/*.md points at a file or folder that exists
    (relative to the file; anchors are not checked), and every code span that is a repository path
    (``acship/...``, ``tests/...``, ``docs/...``, ...) names one that exists."""
    broken = []
    for doc in DOCS:
        text = doc.read_text()
        for target in _links(text):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue                                   # http(s):, mailto:, an anchor in the same file
            path = (doc.parent / target.split("#")[0]).resolve()
            rel = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)
            if not path.exists() and rel not in NOT_YET_IN_TREE:
                broken.append(f"{doc.relative_to(ROOT)}: link ({target})")
        for span in _repo_paths(text):
            if not (ROOT / span.rstrip("/")).exists() and span not in NOT_YET_IN_TREE:
                broken.append(f"{doc.relative_to(ROOT)}: `{span}`")
    assert not broken, "missing targets:\n" + "\n".join(broken)


def test_link_check_catches_a_broken_link(tmp_path):
    text = "see [a](missing.md), ![f](docs/results/case1_summary.png) and `acship/nope.py`, `acship/api.py`"
    assert _links(text) == ["missing.md", "docs/results/case1_summary.png"]
    assert _repo_paths(text) == ["acship/nope.py", "acship/api.py"]
    assert _repo_paths("`docs/results/{case}_{figure}.png` `checkpoints/episode_NNNN.pt`") == []


def test_no_history_references_in_user_docs():
    """User-facing docs cite decisions (D1-D31) and sections, never the issues the work came from."""
    found = [f"{d.relative_to(ROOT)}:{i}: {m.group(0)}" for d in DOCS
             for i, line in enumerate(d.read_text().splitlines(), 1) for m in HISTORY.finditer(line)]
    assert not found, "history references:\n" + "\n".join(found)
    assert HISTORY.search("as issue 7 asks") and HISTORY.search("(issues 7 and 13)") and not HISTORY.search("D7")


def test_readme_is_short():
    n = len((ROOT / "README.md").read_text().splitlines())
    assert n <= 220, f"README.md has {n} lines; the rest belongs in docs/"


def test_readme_test_command_is_the_ci_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert ".venv/bin/python -m pytest -q -n 2 --dist loadgroup" in ci
    assert "python -m pytest -q -n 2 --dist loadgroup" in (ROOT / "README.md").read_text()


# ------------------------------------------------------------------ docstrings

def _public_methods(cls) -> list[str]:
    """Public methods and properties defined by ``cls`` or an acship base class of it."""
    names = []
    for klass in cls.__mro__:
        if not (klass.__module__ or "").startswith("acship"):
            continue
        for name, member in vars(klass).items():
            if name.startswith("_") or name in names:
                continue
            if isinstance(member, (staticmethod, classmethod)):
                member = member.__func__
            if inspect.isfunction(member) or isinstance(member, property):
                names.append(name)
    return names


def missing_api_docstrings() -> list[str]:
    """Names of ``acship.__all__`` (which holds ``acship.api.__all__``) and public methods of its classes
    without a docstring of their own or inherited from the base they override."""
    import acship
    import acship.api

    missing = []
    for name in sorted(set(acship.__all__) | set(acship.api.__all__)):
        obj = getattr(acship, name)
        if inspect.isclass(obj):
            if not (obj.__doc__ or "").strip():
                missing.append(name)
            missing += [f"{name}.{m}" for m in _public_methods(obj) if not inspect.getdoc(getattr(obj, m))]
        elif callable(obj) and not (obj.__doc__ or "").strip():
            missing.append(name)
        elif not callable(obj) and type(obj).__module__.startswith("acship") and not type(obj).__doc__:
            missing.append(name)                           # a registry instance: its class explains it
    return missing


def test_public_api_has_docstrings():
    missing = missing_api_docstrings()
    assert not missing, f"{len(missing)} public names without a docstring: {', '.join(missing)}"


def package_docstring_counts() -> dict[str, int]:
    """Over every module of acship (read with ast): public top-level functions and classes, public methods of
    public classes, and how many of each have no docstring."""
    counts = {"names": 0, "names_missing": 0, "methods": 0, "methods_missing": 0}
    for py in sorted(PKG.rglob("*.py")):
        tree = ast.parse(py.read_text())
        for node in tree.body:
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) or node.name.startswith("_"):
                continue
            counts["names"] += 1
            counts["names_missing"] += ast.get_docstring(node) is None
            if isinstance(node, ast.ClassDef):
                for sub in node.body:
                    if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)) and not sub.name.startswith("_"):
                        counts["methods"] += 1
                        counts["methods_missing"] += ast.get_docstring(sub) is None
    return counts


def test_package_docstring_count_is_measured():
    c = package_docstring_counts()
    assert c["names"] > 100 and c["methods"] > 100             # the walk saw the package
    assert 0 <= c["names_missing"] <= c["names"] and 0 <= c["methods_missing"] <= c["methods"]


def test_every_public_name_and_method_has_a_docstring():
    """Every public top-level function and class of every module, and every public method of those classes."""
    missing = []
    for py in sorted(PKG.rglob("*.py")):
        for node in ast.parse(py.read_text()).body:
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) or node.name.startswith("_"):
                continue
            where = f"{py.relative_to(PKG.parent)}:{node.lineno} {node.name}"
            if ast.get_docstring(node) is None:
                missing.append(where)
            if isinstance(node, ast.ClassDef):
                missing += [f"{where}.{sub.name}" for sub in node.body
                            if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)) and not sub.name.startswith("_")
                            and ast.get_docstring(sub) is None]
    c = package_docstring_counts()
    assert c["names_missing"] == c["methods_missing"] == len(missing) == 0, (
        f"{len(missing)} public names and methods without a docstring: {', '.join(missing)}")


if __name__ == "__main__":
    c = package_docstring_counts()
    print(f"public top-level functions and classes without a docstring: {c['names_missing']} of {c['names']}")
    print(f"public methods of public classes without a docstring: {c['methods_missing']} of {c['methods']}")
    print(f"public API (acship.__all__ and its classes' methods) without one: {len(missing_api_docstrings())}")
