"""The README and docs/: the README stays a five-minute read that shows the paper's figures, the reference lives in
docs/ (one document a subject), and every relative link, image and anchor in them resolves."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from colalib.pipeline import results

ROOT = results.ROOT
DOCS = sorted((ROOT / "docs").glob("*.md"))
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
"""A markdown link or image: ``[text](target)``, ``![alt](target)``."""


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation but ``-`` and ``_`` dropped, spaces to ``-``."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    return {slug(m.group(1)) for m in re.finditer(r"^#{1,6} (.+)$", text, re.M)}


def broken_links(path: Path) -> list[str]:
    """The relative links and images of the markdown file ``path`` whose file, or heading anchor, does not exist."""
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    out = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            out.append(f"{target} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            out.append(f"{target} (no heading #{anchor} in {dest.name})")
    return out


def test_slug_is_githubs():
    assert slug("Changing shipped results, cold runs and parking") == "changing-shipped-results-cold-runs-and-parking"
    assert slug("The world: `colalib/DynamicWeatherDriving-v0`") == "the-world-colalibdynamicweatherdriving-v0"
    assert slug("Scale-out: the paper preset") == "scale-out-the-paper-preset"


def test_a_broken_link_an_image_and_an_anchor_are_found(tmp_path):
    (tmp_path / "b.md").write_text("# Stage times\n")
    (tmp_path / "a.md").write_text("[ok](b.md#stage-times) [web](https://x.org/y) ![img](missing.png)\n"
                                   "[bad](b.md#nothing) [gone](c.md)\n```\n[in code](ignored.md)\n```\n")
    assert broken_links(tmp_path / "a.md") == ["missing.png (no such file)", "b.md#nothing (no heading #nothing in "
                                               "b.md)", "c.md (no such file)"]


@pytest.mark.parametrize("doc", [ROOT / "README.md", *DOCS], ids=lambda p: p.name)
def test_every_relative_link_and_image_resolves(doc):
    assert not broken_links(doc), broken_links(doc)


@pytest.mark.parametrize("doc", [ROOT / "README.md", *DOCS], ids=lambda p: p.name)
def test_every_generated_block_has_one_begin_and_one_end_marker_in_order(doc):
    markers = re.findall(r"<!-- (BEGIN|END) (\S+) -->", doc.read_text())
    names = [n for kind, n in markers if kind == "BEGIN"]
    assert len(names) == len(set(names)), f"a block begins twice in {doc.name}"
    assert markers == [(kind, n) for n in names for kind in ("BEGIN", "END")], markers


def test_the_readme_is_short_shows_the_figures_and_points_into_docs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    figures = set(re.findall(r"!\[[^\]]*\]\((paper_figures/[^)]+\.png)\)", readme))
    assert {f"paper_figures/{n}.png" for n in ("fig_poor", "fig_compare", "fig_regret")} <= figures
    assert any("speed" in f for f in figures) and len(figures) >= 4
    assert len(DOCS) >= 6
    linked = set(re.findall(r"\]\(docs/([\w-]+\.md)", readme))
    assert linked == {p.name for p in DOCS}, "every document in docs/ is linked from the README"
