"""The documentation names files and commands that exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from battle.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_repository_path_in_the_docs_exists(doc: Path) -> None:
    text = doc.read_text()
    paths = set(re.findall(r"(?:src|benchmarks|scripts|docs)/[\w./-]+\.(?:toml|py|sh|md)", text))
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert not missing, f"{doc.name} names files that do not exist: {missing}"


def test_every_battle_subcommand_in_the_readme_exists() -> None:
    text = (ROOT / "README.md").read_text()
    used = set(re.findall(r"^\s*(?:OMP_NUM_THREADS=1 )?battle ([a-z]+)", text, re.MULTILINE))
    _, handlers = build_parser()
    known = {name.split()[0] for name in handlers}  # "victim train" -> victim
    assert used and used <= known, f"unknown subcommands in README: {sorted(used - known)}"
