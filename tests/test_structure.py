"""The house rules of the code base, checked on the source itself.

* No function has more than ``MAX_FUNCTION_LINES`` lines besides its docstring unless the
  docstring says why, in a sentence starting ``Long because``.
* Imports sit at the top of modules; one inside a function carries a comment saying why
  (``# lazy import: <reason>`` on its line or the line above; or, for a module whose every
  function imports lazily, one top-level ``# lazy imports: <reason>`` comment), so hidden
  cycles cannot creep back.
* Public functions of the library's public modules have numpydoc docstrings: a summary
  line and, where they take arguments, a ``Parameters`` section.
* The README's and docs' relative links name files that exist and headings that do.

The layer and cycle rules are import-linter's (``lint-imports``, contracts in pyproject.toml).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("dance", "sim", "mocap", "imitation")
MAX_FUNCTION_LINES = 80


def _modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py"))


def _functions(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(REPO)))
def test_functions_are_short_or_say_why(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    long = []
    for fn in _functions(tree):
        length = fn.end_lineno - fn.lineno + 1
        doc = ast.get_docstring(fn) or ""
        if doc:
            first = fn.body[0]
            length -= first.end_lineno - first.lineno + 1
        if length > MAX_FUNCTION_LINES and "Long because" not in doc:
            long.append(f"{fn.name} ({length} lines, line {fn.lineno})")
    assert not long, f"{path.relative_to(REPO)}: functions over {MAX_FUNCTION_LINES} lines without 'Long because': {long}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(REPO)))
def test_imports_are_at_the_top_or_say_why(path):
    source = path.read_text(encoding="utf-8")
    lines = source.splitlines()
    tree = ast.parse(source)
    hidden = []
    if any(line.startswith("# lazy imports:") for line in lines):
        return
    for fn in _functions(tree):
        for node in ast.walk(fn):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                block = lines[node.lineno - 1: node.end_lineno]
                above = lines[max(0, node.lineno - 4): node.lineno - 1]  # the reason may head its block
                if not any("lazy import:" in line for line in [*block, *above]):
                    hidden.append(f"line {node.lineno}: {lines[node.lineno - 1].strip()}")
    assert not hidden, f"{path.relative_to(REPO)}: imports inside functions without a '# lazy import:' reason: {hidden}"


def _public_api(tree: ast.Module):
    exported = None
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in node.targets):
            exported = set(ast.literal_eval(node.value))
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_") and (
                exported is None or node.name in exported):
            yield node


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(REPO)))
def test_public_functions_have_numpydoc_docstrings(path):
    if path == REPO / "dance" / "cli.py":
        pytest.skip("click commands: their docstrings are the --help text")
    if path.name.startswith("_") and path.name != "__init__.py":
        pytest.skip("a private module: its functions serve the package, not users")
    tree = ast.parse(path.read_text(encoding="utf-8"))
    bad = []
    for fn in _public_api(tree):
        doc = ast.get_docstring(fn)
        args = [a.arg for a in fn.args.posonlyargs + fn.args.args + fn.args.kwonlyargs if a.arg not in ("self", "cls")]
        if not doc:
            bad.append(f"{fn.name}: no docstring")
        elif args and "Parameters\n----------" not in doc:
            bad.append(f"{fn.name}: no 'Parameters' section")
    assert not bad, f"{path.relative_to(REPO)}: {bad}"


def test_docstring_examples_run():
    """The ``>>>`` examples in the library's docstrings are true."""
    import doctest
    import importlib

    failed = []
    for path in _modules():
        if ">>> " not in path.read_text(encoding="utf-8"):
            continue
        name = ".".join(path.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
        result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
        if result.failed:
            failed.append(name)
    assert not failed, f"docstring examples fail in {failed} (run python -m doctest -v on them)"


# ------------------------------------------------------------------------------ documents
def _markdown_files() -> list[Path]:
    return sorted([*REPO.glob("*.md"), *(REPO / "docs").glob("*.md"), *(REPO / "data").rglob("*.md")])


def _github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_document_links_resolve():
    """Every relative link of the README and docs names a file that exists, and an anchor its headings make."""
    texts = {p: p.read_text(encoding="utf-8") for p in _markdown_files()}
    anchors = {p: {_github_anchor(h) for h in re.findall(r"^#+\s+(.*)$", text, re.M)} for p, text in texts.items()}
    broken = []
    for page, text in texts.items():
        for link in re.findall(r"\]\(([^)\s]+)\)", text):
            if link.startswith(("http://", "https://", "mailto:")):
                continue
            path, _, anchor = link.partition("#")
            target = (page.parent / path).resolve() if path else page
            if not target.exists():
                broken.append(f"{page.relative_to(REPO)}: {link} (no such file)")
            elif anchor and target.suffix == ".md" and anchor not in anchors.get(target, set()):
                broken.append(f"{page.relative_to(REPO)}: {link} (no such heading)")
    assert not broken, "\n".join(broken)
