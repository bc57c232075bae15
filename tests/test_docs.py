"""The user documentation stays true to the code (fast: no simulations).

README.md and docs/*.md are checked against the repository: the configuration reference is
the one `jsph.config.reference_markdown` generates, every file path and config key they name
exists, every link and cited section resolves, and nothing cites a file the project does not
ship (the design notes ``method.md`` / ``DESIGN.md`` exist only outside the package; the
shipped method note is ``docs/method.md``).
"""
import dataclasses
import re
from pathlib import Path

import pytest

from jsph import config

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
USER_DOCS = [README, *DOCS]
#: the files whose citations must resolve: documentation, package, configs, scripts, notebooks
SOURCES = sorted([README, *DOCS, *(ROOT / "jsph").rglob("*.py"), *(ROOT / "configs").glob("*.toml"),
                  *(ROOT / "benchmarks").glob("*.py"), *(ROOT / "notebooks").glob("*.ipynb")])
MAX_README_LINES = 300  # 290 at first; 340 with calibration, the stability map and the notebooks; 300 since the API details moved to docs/api.md
SECTIONS = ("scene", "physics", "time", "solver", "sediment", "output")
#: ``sediment.png`` is a file, not a key
FILE_SUFFIXES = {"png", "json", "npz", "toml", "vtk", "md", "csv", "py", "ipynb"}
#: marker of the table of deleted solver switches in docs/method.md (may name them)
REMOVED = "removed-switches"


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _block(text: str, name: str) -> str:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    assert start in text and end in text, f"no {start} ... {end} block"
    return text[text.index(start) + len(start):text.index(end)]


def _without_block(text: str, name: str) -> str:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if start not in text:
        return text
    return text[:text.index(start)] + text[text.index(end) + len(end):]


def _without_python(text: str) -> str:
    """Markdown without its fenced Python examples (``scene.params`` there is not a key)."""
    return re.sub(r"```python\n.*?```", "", text, flags=re.S)


def _headings(path: Path) -> list[str]:
    return [m.group(1).strip() for m in re.finditer(r"^#+ (.+)$", path.read_text(), flags=re.M)]


def _anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")


def test_readme_configuration_reference_is_generated_from_the_code():
    """The block is `reference_markdown()` (regenerate: python benchmarks/write_reference.py)."""
    assert _block(README.read_text(), "config") == "\n" + config.reference_markdown()


def test_configuration_reference_names_every_key():
    text = config.reference_markdown()
    for name, cls in config.tables():
        for f in dataclasses.fields(cls):
            assert f"| `{name}.{f.name}` |" in text, f"{name}.{f.name}"


def test_readme_is_short():
    lines = len(README.read_text().splitlines())
    assert lines <= MAX_README_LINES, f"README.md has {lines} lines (at most {MAX_README_LINES})"


@pytest.mark.parametrize("path", SOURCES, ids=_rel)
def test_no_citation_of_an_unshipped_design_note(path):
    """``method.md`` only as ``docs/method.md`` (or a relative link inside docs/), never
    ``DESIGN.md``."""
    text = path.read_text()
    inside_docs = path.parent == ROOT / "docs"
    bad = []
    for m in re.finditer(r"method\.md|DESIGN\.md", text):
        before = text[max(0, m.start() - 5):m.start()]
        if m.group() == "method.md" and (before.endswith("docs/")
                                          or (inside_docs and before.endswith("]("))):
            continue
        line = text.count("\n", 0, m.start()) + 1
        bad.append(f"{_rel(path)}:{line}: {text.splitlines()[line - 1].strip()}")
    assert not bad, "cites a file the project does not ship:\n" + "\n".join(bad)


def _cited_sections(text: str, target: str):
    """``(section, position)`` of every ``TARGET, "Section"`` citation (whitespace collapsed,
    so a citation may wrap over lines and docstring indentation)."""
    flat = re.sub(r"\s+", " ", text)
    pattern = re.escape(target) + r""",? (?:section )?["']([^"']+)["']"""
    return [m.group(1) for m in re.finditer(pattern, flat)]


@pytest.mark.parametrize("path", SOURCES, ids=_rel)
def test_cited_sections_exist(path):
    """``docs/method.md, "Walls"``, ``docs/validation.md, "..."`` and ``README, "..."`` name
    headings that exist."""
    text = path.read_text()
    missing = []
    for target, doc in (("docs/method.md", ROOT / "docs" / "method.md"),
                        ("docs/validation.md", ROOT / "docs" / "validation.md"),
                        ("README", README)):
        headings = {h.lower() for h in _headings(doc)} if doc.is_file() else set()
        missing += [f"{target}, {s!r}" for s in _cited_sections(text, target)
                    if s.lower() not in headings]
    assert not missing, f"{_rel(path)} cites sections that do not exist: {missing}"


@pytest.mark.parametrize("path", USER_DOCS, ids=_rel)
def test_paths_named_in_the_docs_exist(path):
    text = path.read_text()
    names = re.findall(r"(?<![\w./-])((?:docs|configs|benchmarks|notebooks|jsph|tests)/[\w./-]*\w)",
                       text)
    missing = sorted({n for n in names if not (ROOT / n).exists()})
    assert not missing, f"{_rel(path)} names files that do not exist: {missing}"


@pytest.mark.parametrize("path", USER_DOCS, ids=_rel)
def test_links_and_anchors_resolve(path):
    """Relative Markdown links point at files, and ``file.md#anchor`` at a heading there."""
    bad = []
    for target in re.findall(r"\]\(([^)\s]+)\)", path.read_text()):
        if re.match(r"[a-z]+:", target):
            continue  # an external URL
        file, _, anchor = target.partition("#")
        linked = (path.parent / file).resolve() if file else path
        if not linked.exists():
            bad.append(target)
        elif anchor and linked.suffix == ".md" and anchor not in {_anchor(h) for h in _headings(linked)}:
            bad.append(target)
    assert not bad, f"{_rel(path)}: broken links {bad}"


def _config_keys() -> set[str]:
    return {f"{name}.{f.name}" for name, cls in config.tables() for f in dataclasses.fields(cls)}


@pytest.mark.parametrize("path", USER_DOCS, ids=_rel)
def test_config_keys_named_in_the_docs_exist(path):
    """Every ``section.key`` in the prose exists in `jsph.config` (catches documentation of
    deleted switches; only the table of removed switches in docs/method.md may name them)."""
    text = _without_python(_without_block(path.read_text(), REMOVED))
    pattern = r"(?<![\w.])((?:" + "|".join(SECTIONS) + r")\.\w+)"
    named = {k for k in re.findall(pattern, text) if k.rsplit(".", 1)[1] not in FILE_SUFFIXES}
    unknown = sorted(named - _config_keys())
    assert not unknown, f"{_rel(path)} names config keys that do not exist: {unknown}"


def test_removed_switches_are_gone_from_code_and_configs():
    """The switches of the removed-switches table appear nowhere as ``solver.NAME``, and are
    no field of `jsph.config` (the table itself must list only removed keys)."""
    table = _block((ROOT / "docs" / "method.md").read_text(), REMOVED)
    removed = set(re.findall(r"`(solver\.\w+)`", table))
    assert removed and not removed & _config_keys()
    users = []
    for path in SOURCES:
        text = path.read_text()
        if path.name == "method.md":
            text = _without_block(text, REMOVED)
        users += [f"{_rel(path)}: {k}" for k in removed if re.search(re.escape(k) + r"\b", text)]
    assert not users, f"removed switches still named: {users}"


def test_every_generated_block_has_a_writer():
    """Every marker block in README.md and docs/*.md (except the hand-written table of
    removed switches) is named by a script in benchmarks/ that rewrites it."""
    scripts = "\n".join(p.read_text() for p in (ROOT / "benchmarks").glob("*.py"))
    orphans = []
    for path in USER_DOCS:
        for name in re.findall(r"<!-- ([\w-]+):start -->", path.read_text()):
            if name != REMOVED and not re.search(rf"""["']{re.escape(name)}["']|<!-- {re.escape(name)}:start""", scripts):
                orphans.append(f"{_rel(path)}: {name}")
    assert not orphans, f"marker blocks no script writes: {orphans}"


def test_cg_tol_note_names_a_tolerance_other_than_the_configs():
    """A study's block says what CG tolerance it ran with, and whether the shipped config
    still has it (a study from before the default moved), or why the study chose its own."""
    from jsph import config
    from jsph.io import cg_tol_note
    path = "configs/dam_break.toml"
    now = config.load(ROOT / path).solver.cg_tol
    assert cg_tol_note([now, now], path, ROOT) == f", solver.cg_tol {now:.0e}".replace("e-0", "e-")
    old = cg_tol_note([now / 100], path, ROOT)
    assert old.startswith(", solver.cg_tol ") and f"`{path}` now has" in old
    chose = cg_tol_note([now / 100], path, ROOT, because="a reason")
    assert "now has" not in chose and chose.endswith(", a reason)")
    assert cg_tol_note([], path, ROOT) == ""
