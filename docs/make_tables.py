"""Rewrites the result tables in README.md and docs/ from the files `drake-grasp plot STORE` writes.

A table block is two marker comments and what lies between them:

    <!-- table: results/visuomotor_holds/comparison.md -->
    ...the file's content, written by this script...
    <!-- end table -->

The path is relative to the repository root. `PATH#PREFIX` takes one section of a Markdown file:
the section whose heading text starts with PREFIX (its heading written as a bold line), up to the
next heading of the same or a higher level. Example: `results/niryo/tables/report.md#Table 1`.

    python docs/make_tables.py           # rewrite every block from its file
    python docs/make_tables.py --check   # exit 1 naming each stale block (and each missing file)
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BEGIN = re.compile(r"^<!-- table: (?P<spec>[^>]+?) -->$")
END = "<!-- end table -->"
HEADING = re.compile(r"^(?P<level>#+)\s+(?P<text>.*)$")


class MissingTable(Exception):
    """The file a block names does not exist (or has no such section)."""


@dataclass
class Block:
    spec: str  # PATH or PATH#PREFIX
    begin: int  # line index of the begin marker
    end: int  # line index of the end marker
    body: list[str]  # the lines between them, as they are now

    @property
    def path(self) -> str:
        return self.spec.split("#", 1)[0]

    @property
    def section(self) -> str | None:
        return self.spec.split("#", 1)[1] if "#" in self.spec else None


def documents(root: Path = ROOT) -> list[Path]:
    """README.md and every Markdown page under docs/."""
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def find_blocks(text: str, name: str = "<text>") -> list[Block]:
    lines = text.split("\n")
    blocks, i = [], 0
    while i < len(lines):
        m = BEGIN.match(lines[i].strip())
        if m:
            for j in range(i + 1, len(lines)):
                if lines[j].strip() == END:
                    blocks.append(Block(m["spec"].strip(), i, j, lines[i + 1:j]))
                    i = j
                    break
                if BEGIN.match(lines[j].strip()):
                    raise ValueError(f"{name}:{j + 1}: a table block opens inside the one opened at line {i + 1}")
            else:
                raise ValueError(f"{name}:{i + 1}: table block {m['spec']!r} has no {END!r}")
        i += 1
    return blocks


def section(text: str, prefix: str, name: str) -> str:
    lines = text.rstrip("\n").split("\n")
    for i, line in enumerate(lines):
        m = HEADING.match(line)
        if m and m["text"].startswith(prefix):
            level = len(m["level"])
            body = []
            for nxt in lines[i + 1:]:
                h = HEADING.match(nxt)
                if h and len(h["level"]) <= level:
                    break
                body.append(nxt)
            return f"**{m['text']}**\n\n" + "\n".join(body).strip("\n")
    raise MissingTable(f"{name} has no section whose heading starts with {prefix!r}")


def render(spec: str, root: Path = ROOT) -> str:
    """The text a block of this spec should hold."""
    path = spec.split("#", 1)[0]
    f = root / path
    if not f.is_file():
        hint = f" (written by `drake-grasp plot {Path(path).parent.parent if f.parent.name == 'tables' else Path(path).parent}`)"
        raise MissingTable(f"{path} does not exist{hint}")
    text = f.read_text()
    if "#" in spec:
        return section(text, spec.split("#", 1)[1], path)
    return text.strip("\n")


def stale(doc: Path, root: Path = ROOT) -> list[tuple[Block, str]]:
    """(block, problem) for each block of doc that differs from its file or whose file is missing."""
    name = str(doc.relative_to(root)) if doc.is_relative_to(root) else str(doc)
    out = []
    for b in find_blocks(doc.read_text(), name):
        try:
            want = render(b.spec, root)
        except MissingTable as e:
            out.append((b, f"{name}:{b.begin + 1}: {e}"))
            continue
        if "\n".join(b.body).strip("\n") != want:
            out.append((b, f"{name}:{b.begin + 1}: block {b.spec!r} is stale (run `python docs/make_tables.py`)"))
    return out


def rewrite(doc: Path, root: Path = ROOT) -> list[str]:
    """Rewrites doc's blocks in place; returns the errors (missing files), whose blocks stay as they are."""
    text = doc.read_text()
    lines = text.split("\n")
    errors = []
    for b in reversed(find_blocks(text, str(doc))):
        try:
            want = render(b.spec, root)
        except MissingTable as e:
            errors.append(f"{doc.relative_to(root)}:{b.begin + 1}: {e}")
            continue
        lines[b.begin + 1:b.end] = want.split("\n")
    new = "\n".join(lines)
    if new != text:
        doc.write_text(new)
    return errors[::-1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block is stale or its file missing")
    ap.add_argument("--root", type=Path, default=ROOT, help="the repository root (default: this script's parent's parent)")
    args = ap.parse_args(argv)
    root = args.root.resolve()
    problems = []
    for doc in documents(root):
        if not doc.is_file():
            continue
        if args.check:
            problems += [p for _, p in stale(doc, root)]
        else:
            problems += rewrite(doc, root)
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
