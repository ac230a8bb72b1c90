"""The public API: every name README's API overview lists is importable from ``lgas_jax``."""

import os
import re

import lgas_jax as lg

README = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "README.md")


def _readme_names() -> set:
    text = open(README).read()
    table = text[text.index("| area | public names | what |"):]
    table = table[:table.index("\n\n")]
    names = set()
    for row in table.splitlines()[2:]:
        names |= set(re.findall(r"`(\w+)`", row.split("|")[2]))
    names |= set(re.findall(r"\blg\.(\w+)", text))
    return names


def test_readme_lists_the_api():
    assert len(_readme_names()) > 40


def test_every_readme_name_is_public():
    missing = sorted(n for n in _readme_names() if not hasattr(lg, n))
    assert not missing, f"README lists names lgas_jax does not have: {missing}"


def test_all_names_the_public_api():
    """``__all__`` is the package's public names: README's are in it, so is every public name
    the package imports, each once, sorted."""
    public = set(lg.__all__)
    assert _readme_names() - {"evaluate_into"} <= public | {"lg"}
    imported = {n for n in vars(lg) if not n.startswith("_")} - {"annotations"}
    assert imported <= public, sorted(imported - public)
    assert len(lg.__all__) == len(public) and lg.__all__ == sorted(lg.__all__, key=str.lower)
