"""The documentation (mkdocs.yml, docs/): every public module has its API reference page, the
navigation names pages that exist, the guide's pages find the README sections they take, and
their figures sit next to the committed files they come from. The build itself
(``mkdocs build --strict``, which CI runs as a step of its own) is the slow test here."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _hook():
    """docs/_hooks/reference.py, the hook that generates the reference (it needs no mkdocs)."""
    spec = importlib.util.spec_from_file_location("docs_reference_hook", DOCS / "_hooks" / "reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _public_modules() -> set[str]:
    """Every module an install imports, by the wheel's names (edocs_jax/, and envs/ as
    edocs_jax.envs; a folder is a package when it holds an ``__init__.py``, as setup.py's
    ``find_packages`` has it), less those with a private part (``__main__``, ``_name``)."""
    names = set()
    for folder, package in ((ROOT / "edocs_jax", "edocs_jax"), (ROOT / "envs", "edocs_jax.envs")):
        for path in folder.rglob("*.py"):
            folders = [parent for parent in path.parents if parent == folder or folder in parent.parents]
            if not all((parent / "__init__.py").is_file() for parent in folders):
                continue
            parts = path.relative_to(folder).with_suffix("").parts
            parts = parts[:-1] if parts[-1] == "__init__" else parts
            if not any(part.startswith("_") for part in parts):
                names.add(".".join((package, *parts)))
    return names


def test_every_public_module_has_its_reference_page():
    """The reference is generated from the package tree at build time, so a module added,
    moved or split has its page without editing the docs."""
    pages = _hook().pages()
    assert set(pages) == _public_modules()
    assert len(set(pages.values())) == len(pages), "two modules share a page"
    for name, page in pages.items():
        assert page.startswith("reference/") and page.endswith(".md"), (name, page)
    # Generated, never written by hand (a hand-written page would be shadowed or go stale).
    assert not (DOCS / "reference").exists()


def test_the_reference_navigation_lists_every_page_once():
    hook = _hook()

    def targets(nav):
        for entry in nav:
            (value,) = entry.values()
            yield from targets(value) if isinstance(value, list) else (value,)

    listed = list(targets(hook.navigation()))
    assert sorted(listed) == sorted(["reference/index.md", *hook.pages().values()])
    assert "edocs_jax.loop" in hook.overview() and "edocs_jax.envs.base" in hook.overview()


def _nav_pages(nav) -> list[str]:
    pages = []
    for entry in nav:
        value = next(iter(entry.values())) if isinstance(entry, dict) else entry
        pages += _nav_pages(value) if isinstance(value, list) else [value]
    return pages


def test_the_navigation_names_pages_that_exist_or_are_being_written():
    """mkdocs.yml's guide pages exist in docs/; only the hook's OPTIONAL ones may be missing
    (they are left out of the navigation until they exist)."""
    yaml = pytest.importorskip("yaml")
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    pages = _nav_pages(config["nav"])
    missing = [page for page in pages if not (DOCS / page).is_file() and page not in _hook().OPTIONAL]
    assert not missing, f"mkdocs.yml's nav names pages that docs/ lacks: {missing}"
    written = {str(path.relative_to(DOCS)) for path in DOCS.glob("*.md")}
    assert written <= set(pages), f"pages not in mkdocs.yml's nav: {sorted(written - set(pages))}"


SNIPPET = re.compile(r'^--8<-- "README\.md:([\w-]+)"$', re.M)


def test_the_readme_sections_the_guide_takes_are_marked_in_the_readme():
    """A guide page takes a README section by name (pymdownx.snippets); the README marks it
    with an HTML comment on a line of its own, start before end."""
    readme = (ROOT / "README.md").read_text().splitlines()
    taken = {name for page in DOCS.glob("*.md") for name in SNIPPET.findall(page.read_text())}
    assert taken, "no page takes a README section"
    for name in sorted(taken):
        start = readme.index(f"<!-- --8<-- [start:{name}] -->")
        end = readme.index(f"<!-- --8<-- [end:{name}] -->")
        assert start < end, name
        # A section holds no link into docs/: it is shown on a page of docs/ too.
        assert "](docs/" not in "\n".join(readme[start:end]), name


def test_the_readme_keeps_its_two_commands_first():
    readme = (ROOT / "README.md").read_text().splitlines()
    assert readme[3:5] == [
        "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/python -m edocs_jax",
        'python3 -m venv .venv && .venv/bin/pip install -e ".[test]" && .venv/bin/python -m pytest -n 2',
    ]


def test_every_figure_of_the_guide_sits_next_to_the_committed_file_it_comes_from():
    """The guide's own text (the README's sections it takes are checked in the README), by the
    rule of tests/experiments/test_published.py (tests/published.py)."""
    from tests.published import blocks, figures, names_a_committed_file

    found = []
    for page in sorted(DOCS.glob("*.md")):
        for block in blocks(page.read_text()):
            if figures(block) and not names_a_committed_file(block):
                found.append((page.name, block[:120], figures(block)))
    assert not found, "\n".join(map(str, found))


@pytest.mark.slow
def test_the_docs_build_with_warnings_as_errors(tmp_path):
    """``mkdocs build --strict``, as CI runs it: a broken link or cross-reference, a page the
    navigation names that is missing, a docstring that does not parse, each fails it."""
    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings_handlers") is None:
        pytest.skip('mkdocs is not installed: .venv/bin/pip install -e ".[docs]"')
    site = tmp_path / "site"
    built = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(site)], cwd=ROOT,
                           capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stderr[-4000:]
    for page in _hook().pages().values():
        html = site / page.removesuffix(".md").removesuffix("/index")
        assert (html / "index.html").is_file(), page
    assert (site / "several_gpus" / "index.html").is_file() == (DOCS / "several_gpus.md").is_file()
    # Sphinx roles became links: train_seeds on the package's page links to its own page.
    package_page = (site / "reference" / "edocs_jax" / "index.html").read_text()
    assert 'href="api/#edocs_jax.api.train_seeds"' in package_page
