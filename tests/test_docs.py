"""The documentation stays true to the code.

1. Every ```python block of docs/**/*.md and README.md runs: the blocks of one file in
   order, in one namespace, in a temporary working directory, with matplotlib on Agg.
   A block marked ```python no-run is only compiled; it is meant for live meshcat
   displays alone, and must call ``show(``.
2. docs/api.md equals the output of scripts/gen_api_docs.py.
3. Every `file.py:function` reference of docs/math.md names a file and a function, class,
   method or constant that exist.
4. Relative links between the pages resolve, and docs/index.md lists every page.
"""

from __future__ import annotations

import ast
import difflib
import importlib.util
import os
import re
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.rglob("*.md"))
FILES = PAGES + [ROOT / "README.md"]


def code_blocks(path: Path) -> list[tuple[str, str, int]]:
    """(info string, code, line of the opening fence) of every fenced block of ``path``."""
    blocks, info, start, lines = [], None, 0, []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        stripped = line.strip()
        if info is None:
            if stripped.startswith("```"):
                info, start, lines = stripped[3:].strip(), number, []
        elif stripped == "```":
            blocks.append((info, "\n".join(lines) + "\n", start))
            info = None
        else:
            lines.append(line)
    assert info is None, f"{path}: the fence opened at line {start} is never closed"
    return blocks


def python_blocks(path: Path) -> list[tuple[bool, str, int]]:
    """(runs, code, line) of the python blocks of ``path``; bad info strings fail."""
    blocks = []
    for info, code, line in code_blocks(path):
        words = info.split()
        if not words or not words[0].lower().startswith("py"):
            continue
        where = f"{path.relative_to(ROOT)}:{line}"
        assert words[0] == "python", f"{where}: write ```python, not ```{words[0]}"
        assert words[1:] in ([], ["no-run"]), f"{where}: unknown block option {words[1:]}"
        runs = not words[1:]
        if not runs:
            assert "show(" in code, (f"{where}: ```python no-run is for live meshcat "
                                     "displays only (ddpkit.viz.show); this block must run")
        blocks.append((runs, code, line))
    return blocks


def _ids(paths):
    return [str(p.relative_to(ROOT)) for p in paths]


@pytest.mark.parametrize("path", [p for p in FILES if python_blocks(p)],
                         ids=_ids([p for p in FILES if python_blocks(p)]))
def test_code_blocks_run(path, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    blocks = python_blocks(path)
    if any(re.search(r"^\s*import crocoddyl", code, re.M) for _, code, _ in blocks):
        pytest.importorskip("crocoddyl")

    def no_live_display(*args, **kwargs):
        raise AssertionError("a block that runs starts a meshcat server: mark it "
                             "```python no-run")

    if any("viz" in code for _, code, _ in blocks):
        import ddpkit.viz

        monkeypatch.setattr(ddpkit.viz, "show", no_live_display)
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__docs__"}
    try:
        for runs, code, line in blocks:
            compiled = compile(code, f"{path.relative_to(ROOT)}, block at line {line}", "exec")
            if runs:
                exec(compiled, namespace)
    finally:
        plt.close("all")


def _load_generator():
    spec = importlib.util.spec_from_file_location("gen_api_docs",
                                                  ROOT / "scripts" / "gen_api_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_api_reference_is_generated_from_the_code():
    expected = _load_generator().render()
    current = (DOCS / "api.md").read_text(encoding="utf-8")
    if current != expected:
        diff = "".join(list(difflib.unified_diff(current.splitlines(True),
                                                 expected.splitlines(True), "docs/api.md",
                                                 "generated"))[:60])
        pytest.fail("docs/api.md is stale: run `python scripts/gen_api_docs.py`\n" + diff)


def test_api_generator_is_deterministic():
    generator = _load_generator()
    assert generator.render() == generator.render()


REFERENCE = re.compile(r"`((?:ddpkit|tests|scripts)/[\w/]+\.py):([A-Za-z_][\w.]*)`")
FILE_REFERENCE = re.compile(r"`((?:ddpkit|tests|scripts|docs)/[\w/.]+\.(?:py|md))`")


def _defines(tree: ast.Module, qualname: str) -> bool:
    """True if ``qualname`` (a.b.c) is a function, class, method or assigned name of the
    parsed module."""
    body = tree.body
    for i, part in enumerate(qualname.split(".")):
        found = None
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                if node.name == part:
                    found = node
            elif isinstance(node, (ast.Assign, ast.AnnAssign)) and i == len(qualname.split(".")) - 1:
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                if any(isinstance(t, ast.Name) and t.id == part for t in targets):
                    found = node
        if found is None:
            return False
        body = getattr(found, "body", [])
    return True


def test_math_references_exist():
    text = (DOCS / "math.md").read_text(encoding="utf-8")
    references = REFERENCE.findall(text)
    assert len(references) >= 30, "docs/math.md should cite the code beside each equation"
    trees: dict[str, ast.Module] = {}
    missing = []
    for path, qualname in references:
        file = ROOT / path
        if not file.is_file():
            missing.append(f"{path} (no such file)")
            continue
        tree = trees.setdefault(path, ast.parse(file.read_text(encoding="utf-8")))
        if not _defines(tree, qualname):
            missing.append(f"{path}:{qualname}")
    for path in FILE_REFERENCE.findall(text):
        if not (ROOT / path).is_file():
            missing.append(f"{path} (no such file)")
    assert not missing, "docs/math.md cites what the code does not define:\n" + "\n".join(
        sorted(set(missing)))


LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")


def test_links_resolve_and_index_lists_every_page():
    broken = []
    for path in FILES:
        for target in LINK.findall(path.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
                continue
            resolved = (path.parent / target).resolve()
            if not resolved.exists():
                broken.append(f"{path.relative_to(ROOT)} -> {target}")
    assert not broken, "broken links:\n" + "\n".join(broken)
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    listed = {(DOCS / target).resolve() for target in LINK.findall(index)}
    unlisted = [str(p.relative_to(ROOT)) for p in PAGES
                if p.name != "index.md" and p.resolve() not in listed]
    assert not unlisted, f"docs/index.md does not list: {unlisted}"


def test_pages_cite_nothing_a_user_does_not_have():
    """No page but the generated api.md and math.md (owned elsewhere) cites BENCHMARKS.md or
    "the seed", which ship with no install; docs/problems.md defines the problems instead."""
    cited = re.compile(r"BENCHMARKS|seed §|the seed\b|seed's")
    found = [f"{path.relative_to(ROOT)}:{number}" for path in FILES
             if path.name not in ("api.md", "math.md")
             for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
             if cited.search(line)]
    assert not found, "pages citing BENCHMARKS.md or the seed:\n" + "\n".join(found)
    problems = (DOCS / "problems.md").read_text(encoding="utf-8")
    for value in ("N = 100", "dt = 0.02", "dt = 0.01", "N = 33", "(0.4, 0.2, 0.4)",
                  "1e4", "87 N m", "0.1 ≤ u ≤ 5", "Mastalli", "Carpentier and Mansard"):
        assert value in problems, value
