"""The README and docs/: generated tables current, the Quick start's two commands, the README's
length, and every relative link pointing at a file that exists."""

from __future__ import annotations

import importlib.util
import re
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

_spec = importlib.util.spec_from_file_location("make_tables", ROOT / "docs" / "make_tables.py")
make_tables = importlib.util.module_from_spec(_spec)
sys.modules["make_tables"] = make_tables  # dataclasses look their module up there
_spec.loader.exec_module(make_tables)

# stores whose tables may be absent from a checkout for now: their block is skipped, not failed
PENDING_STORES = ("results/niryo/",)


def _blocks():
    out = []
    for doc in make_tables.documents(ROOT):
        for b in make_tables.find_blocks(doc.read_text(), str(doc)):
            out.append(pytest.param(doc, b, id=f"{doc.relative_to(ROOT)}:{b.spec}"))
    return out


@pytest.mark.parametrize("doc,block", _blocks())
def test_table_block_is_current(doc, block):
    if not (ROOT / block.path).is_file() and block.path.startswith(PENDING_STORES):
        pytest.skip(f"{block.path} is not in this checkout yet: run `drake-grasp plot "
                    f"{'/'.join(block.path.split('/')[:2])}` then `python docs/make_tables.py`")
    want = make_tables.render(block.spec, ROOT)
    assert "\n".join(block.body).strip("\n") == want, (
        f"{doc.relative_to(ROOT)}:{block.begin + 1}: block {block.spec!r} is stale: run `python docs/make_tables.py`")


def _tmp_repo(tmp_path: Path, readme: str, files: dict[str, str]) -> Path:
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text(readme)
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return tmp_path


def test_check_detects_a_stale_block_and_rewrite_fixes_it(tmp_path, capsys):
    from drake_grasp.core.paths import CANONICAL_VISUOMOTOR_STORE

    rel = f"{CANONICAL_VISUOMOTOR_STORE.relative_to(ROOT)}/comparison.md"  # the README's visuomotor table
    table = (ROOT / rel).read_text()
    root = _tmp_repo(tmp_path, README.read_text(), {rel: table})
    shutil.copy(ROOT / "docs" / "visuomotor.md", root / "docs" / "visuomotor.md")
    # a stale copy: the store's file changes (its first rate), the README does not
    first = re.search(r"\d+\.\d %", table).group(0)
    (root / rel).write_text(table.replace(first, "12.3 %", 1))
    assert make_tables.main(["--check", "--root", str(root)]) == 1
    err = capsys.readouterr().err
    assert "README.md:" in err and f"'{rel}' is stale" in err
    assert "docs/visuomotor.md:" in err
    make_tables.main(["--root", str(root)])  # rewrites the visuomotor blocks (the Niryo ones may stay missing)
    capsys.readouterr()
    assert "12.3 %" in (root / "README.md").read_text()
    problems = [p for doc in make_tables.documents(root) if doc.is_file() for _, p in make_tables.stale(doc, root)]
    assert not [p for p in problems if rel in p]


def test_missing_file_is_a_one_line_error(tmp_path, capsys):
    root = _tmp_repo(tmp_path, "# x\n\n<!-- table: results/none/tables/report.md#Table 1 -->\n<!-- end table -->\n", {})
    assert make_tables.main(["--check", "--root", str(root)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "results/none/tables/report.md does not exist" in err[0] and "drake-grasp plot results/none" in err[0]


def test_section_of_a_report():
    text = "# Report\n\n## Table 1: perpendicular GDP (7 trials)\n\n| a |\n|---|\n| 1 |\n\n## Table 2: lateral\n\n| b |\n"
    assert make_tables.section(text, "Table 1", "r.md") == "**Table 1: perpendicular GDP (7 trials)**\n\n| a |\n|---|\n| 1 |"
    with pytest.raises(make_tables.MissingTable):
        make_tables.section(text, "Table 9", "r.md")


def test_quick_start_has_exactly_the_two_commands():
    text = README.read_text()
    m = re.search(r"^## Quick start\n(.*?)(?=^## )", text, re.S | re.M)
    assert m, "README has no '## Quick start' section"
    commands = [line.split("#", 1)[0].strip() for line in m.group(1).splitlines() if line.startswith("    ")]
    assert commands == ["make demo", "make test"]


def test_readme_is_short():
    n = len(README.read_text().splitlines())
    assert n <= 200, f"README.md has {n} lines (at most 200: the rest belongs in docs/)"


LINK = re.compile(r"\]\(([^)\s]+)\)")


def _links():
    out = []
    for doc in [README, *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in LINK.findall(doc.read_text()):
            path = target.split("#", 1)[0]
            if not path or re.match(r"^[a-z]+:", path):
                continue  # an anchor or a URL
            if doc == README and not path.startswith("docs/"):
                continue
            out.append((doc, path))
    return out


def test_docs_links_point_at_files():
    links = _links()
    assert any(doc == README for doc, _ in links)
    missing = [f"{doc.relative_to(ROOT)} -> {p}" for doc, p in links if not (doc.parent / p).resolve().is_file()]
    assert not missing, "links to missing files: " + ", ".join(missing)
