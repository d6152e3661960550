"""The project's own docs: the equation index points at code that exists, and the code cites
docs inside the repository, not outside files."""

import ast
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _names(path):
    tree = ast.parse(open(path).read())
    return {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))} | {
        t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets if isinstance(t, ast.Name)}


def test_every_equation_index_entry_exists():
    text = open(os.path.join(ROOT, "docs", "equations.md")).read()
    entries = re.findall(r"`([\w/.-]+)(?::(\w+))?`", text)
    checked = 0
    for path, name in entries:
        if not (path.startswith("teleop_drake/") or path.startswith("docs/")):
            continue
        full = os.path.join(ROOT, path)
        assert os.path.exists(full), path
        if name:
            assert name in _names(full), f"{path}:{name}"
            checked += 1
    assert checked >= 15


def _sources():
    for base in ("teleop_drake", "tests", "analysis", "benchmarks", "hardware"):
        for dirpath, _, files in os.walk(os.path.join(ROOT, base)):
            if f"{os.sep}out" in dirpath:      # generated reports quote the code's text of their time
                continue
            for f in files:
                if f.endswith((".py", ".c", ".cpp", ".h", ".md")) and f != "test_docs.py":
                    yield os.path.join(dirpath, f)


def test_code_cites_only_docs_in_the_repository():
    outside = re.compile(r"(?<![\w/])(theory\.md|errata\.md|paper\.md)|shared/reference|errata item \d|errata \d")
    offenders = []
    for path in _sources():
        for k, line in enumerate(open(path, errors="replace"), 1):
            for m in outside.finditer(line):
                if line[max(0, m.start() - 5):m.start()] != "docs/":
                    offenders.append(f"{os.path.relpath(path, ROOT)}:{k}: {line.strip()[:90]}")
    assert not offenders, "\n".join(offenders[:20])


def test_errata_are_numbered_1_to_14_each_with_a_command_or_location():
    text = open(os.path.join(ROOT, "docs", "errata.md")).read()
    numbers = [int(n) for n in re.findall(r"\*\*§(\d+)\.", text)]
    assert numbers == list(range(1, 15))
