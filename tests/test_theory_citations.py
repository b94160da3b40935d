"""Every equation and section of docs/theory.md cited in the project exists there."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "theory.md"
SCANNED = ("coupler", "rve_gen", "workflows", "benchmarks", "tests", "docs", "lammps_inputs")
SUFFIXES = {".py", ".md", ".lmp", ".toml", ".sbatch"}

_EQUATION = re.compile(r"docs/theory\.md \((\d+)\)(?:\s*[-–]\s*\((\d+)\))?")
_SECTION = re.compile(r"docs/theory\.md §(\d+)(?:\s*[-–]\s*(\d+))?")


def _sources() -> list[Path]:
    files = [ROOT / "README.md"]
    for top in SCANNED:
        files += [p for p in sorted((ROOT / top).rglob("*")) if p.suffix in SUFFIXES]
    return [p for p in files if p != PAGE]


def defined_equations(text: str) -> set[int]:
    """Equation numbers written as ``(n)`` after the formula on an indented display line."""
    numbers = set()
    for line in text.splitlines():
        if line.startswith("    "):
            numbers |= {int(n) for n in re.findall(r"\S\s{2,}\((\d+)\)(?=\s|$)", line)}
    return numbers


def defined_sections(text: str) -> set[int]:
    return {int(n) for n in re.findall(r"^## (\d+)\. ", text, flags=re.MULTILINE)}


def citations(pattern: re.Pattern, text: str) -> set[int]:
    cited = set()
    for m in pattern.finditer(text):
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) else a
        cited |= set(range(a, b + 1))
    return cited


def test_theory_defines_a_contiguous_numbering():
    text = PAGE.read_text()
    eqs = defined_equations(text)
    assert eqs == set(range(1, max(eqs) + 1))
    sections = defined_sections(text)
    assert sections == set(range(1, max(sections) + 1)) and max(sections) >= 8


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_cited_equation_and_section_exists(path):
    text = PAGE.read_text()
    body = path.read_text(errors="replace")
    missing_eq = citations(_EQUATION, body) - defined_equations(text)
    missing_sec = citations(_SECTION, body) - defined_sections(text)
    assert not missing_eq, f"{path.name} cites equations {sorted(missing_eq)} not in theory.md"
    assert not missing_sec, f"{path.name} cites sections {sorted(missing_sec)} not in theory.md"


#: the old citation form, pointing at a theory file the project does not ship
_STALE = re.compile("THE" + r"ORY(\.md| \(| §)")


def test_no_citation_points_at_the_unshipped_theory_file():
    stale = [str(p.relative_to(ROOT)) for p in _sources() if _STALE.search(p.read_text())]
    assert not stale


def test_citation_parser_finds_ranges():
    assert citations(_EQUATION, "see docs/theory.md (8)-(10) and docs/theory.md (23)") == {
        8,
        9,
        10,
        23,
    }
    assert citations(_SECTION, "docs/theory.md §1–3") == {1, 2, 3}


_LAMMPS_HEADINGS = re.compile(r'docs/lammps_engine\.md, "([^"]+)"')


def test_no_source_cites_a_file_that_does_not_ship():
    """Failed before the fix: seven places cited the LAMMPS notes file, which does not ship.
    Every docs/lammps_engine.md "Heading" cited instead is in a heading or bold lead-in."""
    unshipped = "LAMMPS-" + "NOTES"  # spelled apart so that this file does not cite it
    page = (ROOT / "docs" / "lammps_engine.md").read_text()
    leads = re.findall(r"^#+ (.+)$|\*\*([^*]+)\.\*\*", page, flags=re.MULTILINE)
    leads = " | ".join(a or b for a, b in leads).lower()
    for path in _sources():
        text = path.read_text()
        assert unshipped not in text, path
        for heading in _LAMMPS_HEADINGS.findall(" ".join(text.split())):
            assert heading.lower() in leads, (path, heading)
