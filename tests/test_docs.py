"""The house rules that a file listing can check: the README a newcomer finishes, the notebook's index,
a small results/ folder, no module over 400 lines, a few top-level modules."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_is_short_and_its_lines_fit():
    lines = (ROOT / "README.md").read_text().split("\n")
    assert len(lines) <= 150
    assert max(len(line) for line in lines) <= 120


def test_every_study_is_indexed_with_a_status():
    index = (ROOT / "experiments" / "README.md").read_text()
    studies = sorted(p.name for p in (ROOT / "experiments").iterdir() if p.is_dir() and not p.name.startswith("__"))
    listed = re.findall(r"^- \[([\w-]+)\]\(\1/\) — \*\*([^*]+)\*\*", index, flags=re.M)
    assert sorted(name for name, _ in listed) == studies
    for name, status in listed:
        # ("open": a study whose runs have not finished says so, and changes no default)
        assert status.startswith(("became a default", "rejected", "superseded by", "open")), (name, status)
        assert (ROOT / "experiments" / name / "README.md").is_file(), name


def test_every_retired_option_names_a_study_that_exists():
    from failmaker.config.retired import RETIRED

    for name, (_, study) in RETIRED.items():
        readme = ROOT / study / "README.md"
        assert readme.is_file(), (name, study)
        assert f"`{name}`" in readme.read_text(), (name, study)


def test_the_package_is_layered_and_small():
    pkg = ROOT / "failmaker"
    assert len([p for p in pkg.glob("*.py")]) <= 12
    long = [str(p.relative_to(ROOT)) for p in pkg.rglob("*.py") if len(p.read_text().split("\n")) > 401]
    assert not long, long
    assert len([p for p in (ROOT / "results").rglob("*") if p.is_file()]) <= 60


def test_few_imports_of_the_package_inside_functions_each_with_its_reason():
    import ast

    inside = []
    for p in (ROOT / "failmaker").rglob("*.py"):
        src = p.read_text()
        for fn in ast.walk(ast.parse(src)):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("failmaker"):
                        line = src.split("\n")[node.lineno - 1]
                        inside.append((p.name, node.lineno, "#" in line))
    assert len(inside) <= 10, inside
    assert all(reason for _, _, reason in inside), inside  # each says why (a quick `failmaker --help`)
