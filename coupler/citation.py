"""The publication this project reproduces, written once for the README, reports and CITATION.cff.

The paper's text reached the project without a title page: its first words and
its own section/figure numbers are what the project can quote.  The closely
related article by Meier, Steinmann and Kuhl presents the same method (Taylor
assumption, Hill's theorem, consistent tangent), the RVE-size study with the
contact normal density and the slope stability benchmark.
"""

from __future__ import annotations

#: the first words of the reproduced paper's abstract (its title page is not in the project)
PAPER_ABSTRACT_START = (
    "Numerical simulation and computational visualization of the failure characteristics "
    "of confined granular assemblies"
)

#: the closely related journal article (authors, title, journal, landing page)
RELATED_ARTICLE = {
    "authors": ("H. A. Meier", "P. Steinmann", "E. Kuhl"),
    "title": (
        "Towards multiscale computation of confined granular media - "
        "Contact forces, stresses and tangent operators"
    ),
    "journal": "Technische Mechanik",
    "url": "https://journals.ub.ovgu.de/index.php/techmech/article/view/825",
}


def citation_line() -> str:
    """One Markdown sentence naming the reproduced paper and the related article."""
    a = RELATED_ARTICLE
    return (
        f'The paper: its abstract begins "{PAPER_ABSTRACT_START}" (its text reached the '
        "project without the title page, so its authors, journal and DOI are not given); "
        f'the same method and benchmark: {", ".join(a["authors"])}, "{a["title"]}", '
        f"*{a['journal']}*, <{a['url']}>."
    )
