"""Docstrings and docs name only things that exist (no stale identifiers or paths).

Checked, in every docstring of the package (module, class, function and attribute
docstrings):

* every double-backticked identifier (``name`` or ``a.b.name``) is a name used in the
  project's code (a variable, attribute, argument, function, class, import or a word
  of a non-docstring string literal; case-insensitive), or an attribute of Gymnasium;
* every double-backticked repository path (``docs/safety.md``) exists;
* every Sphinx cross-reference to ``aiauv_gym.…`` (``:class:`~aiauv_gym.x.Y```)
  and every double-backticked ``aiauv_gym.…`` dotted path resolves.

In ``docs/*.md``, every backticked repository path and ``aiauv_gym.…`` dotted path
exists. Math symbols belong in ``:math:`` there, not in code markup.
"""

from __future__ import annotations

import ast
import importlib
import re
from functools import cache
from pathlib import Path

import gymnasium
import gymnasium.vector
import gymnasium.wrappers

ROOT = Path(__file__).resolve().parents[1]
CODE_DIRS = ("aiauv_gym", "benchmarks", "scripts", "baselines", "tests")
PATH = re.compile(r"[\w.-]+(/[\w.-]+)+\.(py|md|yml|yaml|json|sh|toml|csv|txt|png|svg)")
IDENT = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")
#: Paths that name outputs a command writes (``runs/`` is ignored by git) or a
#: placeholder folder (``DIR/summary.json``), not files of the repository.
OUTPUT = re.compile(r"(runs|[A-Z_]+)/.*")
ROLE = re.compile(r":(?:func|class|meth|attr|mod|data|obj|exc):`~?([^`]+)`")
NOT_INSTALLED = {"Gymnasium2SafetyGymnasium"}
"""Names of libraries that are not dependencies (Safety-Gymnasium), cited for comparison."""


def _sources() -> list[Path]:
    files = [p for d in CODE_DIRS for p in (ROOT / d).rglob("*.py")]
    return files + sorted(ROOT.glob("*.py"))


def _docstring_nodes(tree: ast.AST) -> list[ast.Constant]:
    out = []
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            out += [
                st.value
                for st in body
                if isinstance(st, ast.Expr)
                and isinstance(st.value, ast.Constant)
                and isinstance(st.value.value, str)
            ]
    return out


@cache
def _index() -> tuple[frozenset[str], tuple[tuple[str, str], ...]]:
    """(lower-cased names used in code, (file, docstring) of the package)."""
    names: set[str] = set()
    docs = []
    for path in _sources():
        tree = ast.parse(path.read_text())
        ds = _docstring_nodes(tree)
        skip = {id(d) for d in ds}
        if path.relative_to(ROOT).parts[0] == "aiauv_gym":
            docs += [(str(path.relative_to(ROOT)), d.value) for d in ds]
        for node in ast.walk(tree):
            if isinstance(node, ast.Name):
                names.add(node.id)
            elif isinstance(node, ast.Attribute):
                names.add(node.attr)
            elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                names.add(node.name)
            elif isinstance(node, ast.arg):
                names.add(node.arg)
            elif isinstance(node, ast.keyword) and node.arg:
                names.add(node.arg)
            elif isinstance(node, ast.alias):
                names.update((node.asname or node.name).split("."))
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                if id(node) not in skip:
                    names.update(re.findall(r"[A-Za-z_]\w*", node.value))
    for data in (ROOT / "aiauv_gym").rglob("*.json"):  # packaged configs' keys
        names.update(re.findall(r"[A-Za-z_]\w*", data.read_text()))
    return frozenset(n.lower() for n in names), tuple(docs)


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for part in parts[i:]:
                obj = getattr(obj, part)
        except AttributeError:
            return False
        return True
    return False


def _external(name: str) -> bool:
    spaces = (gymnasium, gymnasium.wrappers, gymnasium.vector, gymnasium.vector.AutoresetMode)
    return name in NOT_INSTALLED or any(hasattr(space, name) for space in spaces)


def _stale(docs, names) -> set[tuple[str, str]]:
    """(file, identifier) of every double-backticked identifier not in ``names``."""
    bad = set()
    for where, text in docs:
        for tok in re.findall(r"``([^`]+)``", text):
            if IDENT.fullmatch(tok):
                last = tok.split(".")[-1]
                if last.lower() not in names and not _external(last):
                    bad.add((where, tok))
    return bad


def test_docstring_identifiers_exist():
    names, docs = _index()
    bad = _stale(docs, names)
    assert not bad, sorted(bad)


def test_docstring_paths_and_references_resolve():
    _, docs = _index()
    bad = set()
    for where, text in docs:
        for ref in ROLE.findall(text):
            target = ref.split("<")[-1].rstrip(">").strip() if "<" in ref else ref
            if target.startswith("aiauv_gym.") and not _resolves(target):
                bad.add((where, target))
        for tok in re.findall(r"``([^`]+)``", text):
            if PATH.fullmatch(tok) and not OUTPUT.fullmatch(tok) and not (ROOT / tok).exists():
                bad.add((where, tok))
            if tok.startswith("aiauv_gym.") and IDENT.fullmatch(tok) and not _resolves(tok):
                bad.add((where, tok))
    assert not bad, sorted(bad)


def test_docs_paths_and_dotted_names_exist():
    bad = set()
    for md in sorted((ROOT / "docs").glob("*.md")):
        for tok in re.findall(r"`([^`\n]+)`", md.read_text()):
            if PATH.fullmatch(tok) and not OUTPUT.fullmatch(tok) and not (ROOT / tok).exists():
                bad.add((md.name, tok))
            if tok.startswith("aiauv_gym.") and IDENT.fullmatch(tok) and not _resolves(tok):
                bad.add((md.name, tok))
    assert not bad, sorted(bad)


def test_the_checks_catch_a_stale_name():
    names, _ = _index()
    stale = "rest" + "_speed"  # the certificate's old docstring named it; no code does
    text = f"Stops at ``{stale}``, after ``DEFAULT_BRAKE_RATE`` and ``TimeLimit``."
    assert _stale([("x.py", text)], names) == {("x.py", stale)}
    assert not _resolves("aiauv_gym.wrappers.certificate.no_such_kernel")
    assert _resolves("aiauv_gym.control.safe_set.SafeSet.kernel_args")
