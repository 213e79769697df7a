"""How the published documents are read for measured figures: a document's blocks, the figures
in a block, and whether a block names a committed file (the rule that every published figure sits
next to the committed file it comes from)."""

from __future__ import annotations

import re

from tests.helpers import ROOT

DOCS = ("README.md", "BENCHMARKS.md", "REPRODUCTION.md")
# A measured figure: a number with a decimal point, or a number with a unit (seconds, minutes,
# a percentage, a ratio, a size). Bare integers are counts and settings (40 iterations, K = 5),
# which the code defines; so is a number set, bounded or targeted (λ = 0.5, ≥ 0.91, < 1 ms),
# and a product of settings (4 × 50 steps).
_UNIT = r"(?:s|ms|µs|min|minutes?|hours?|h|%|×|x|GiB|MiB|GB|MB|KB|px|it/s|M|k)(?!\w)(?!\s*\d)"
FIGURE = re.compile(r"(?<![\w.\-/§])(\d[\d ]*\.\d+(?:\s?" + _UNIT + r")?|\d+\s?" + _UNIT + r")")
SETTING = re.compile(r"(?:[=<>≤≥]=?|\bat most|\bat least)\s*[\d.][\d., ]*\s?\w*")
# References into the paper or a document (§3.2, Eqs. (1)-(2), Table 5, Figure 4, Appendix A.2,
# lines 1-5) and version numbers are not figures.
REFERENCE = re.compile(
    r"(?:§|Eqs?\.\s*|Tables?\s+|Figures?\s+|Appendix\s+|Algorithm\s+|lines?\s+|Sections?\s+)"
    r"[\dA-Z(][\w.\-)]*(?:(?:,\s*|\s*-\s*|\s+and\s+|\s*…\s*)[\dA-Z(][\w.\-)]*)*"
    r"|\b(?:jax|jaxlib|brax|mujoco|mujoco-mjx|warp-lang|Python|CUDA|orbax|optax|flax|evosax|playground|qdax)\s+\d[\d.]*"
)
# A committed file named in backticks (a path from the repository's root; code files define
# settings, they back no measured figure).
FILE = re.compile(r"`([\w./\-]+\.(?:json|md|tgz|csv|jsonl|png))(?::[\w./\-]+)?`")


def blocks(text: str) -> list[str]:
    """A document's paragraphs, list items, headings and tables, without its code blocks."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    out: list[str] = []
    current: list[str] = []
    for line in text.splitlines():
        stripped = line.lstrip()
        starts_item = re.match(r"(?:[-*]|\d+\.)\s", stripped) is not None
        if not stripped or line.startswith("#") or (starts_item and current):
            if current:
                out.append("\n".join(current))
            current = []
            if line.startswith("#"):
                out.append(line)
                continue
            if not stripped:
                continue
        current.append(line)
    if current:
        out.append("\n".join(current))
    return out


def figures(block: str) -> list[str]:
    """The measured figures of a block (its inline code and references left out)."""
    return FIGURE.findall(SETTING.sub("", REFERENCE.sub("", re.sub(r"`[^`]*`", "", block))))


def names_a_committed_file(block: str) -> bool:
    return any((ROOT / path).is_file() for path in FILE.findall(block))
