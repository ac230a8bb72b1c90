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
