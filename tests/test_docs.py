"""The documentation names files and commands that exist, and its headline numbers are the
committed records'."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from battle.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [
    ROOT / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),
    ROOT / "benchmarks" / "README.md",
    ROOT / "benchmarks" / "results" / "README.md",
]
BENCH = ROOT / "benchmarks" / "battle"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_repository_path_in_the_docs_exists(doc: Path) -> None:
    text = doc.read_text()
    paths = set(re.findall(r"(?:src|benchmarks|scripts|docs)/[\w./-]+\.(?:toml|py|sh|md)", text))
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert not missing, f"{doc.name} names files that do not exist: {missing}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_in_the_docs_resolves(doc: Path) -> None:
    links = re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", doc.read_text())
    missing = sorted(link for link in links if not (doc.parent / link).exists())
    assert not missing, f"{doc.name} links to files that do not exist: {missing}"


def test_the_benchmarks_index_lists_every_script_and_only_those() -> None:
    bench = ROOT / "benchmarks"
    text = (bench / "README.md").read_text()
    listed = {p for p in re.findall(r"`([\w/]+\.py)`", text) if (bench / p).parent.is_dir()}
    present = {str(p.relative_to(bench)) for p in bench.rglob("*.py")}
    assert listed == present, (
        f"unlisted: {sorted(present - listed)}; gone: {sorted(listed - present)}"
    )
    assert not list(bench.rglob("*.sh")), "launch runs with battle commands (docs/results.md)"


def test_every_battle_subcommand_in_the_readme_exists() -> None:
    text = (ROOT / "README.md").read_text()
    used = set(re.findall(r"^\s*(?:OMP_NUM_THREADS=1 )?battle ([a-z]+)", text, re.MULTILINE))
    _, handlers = build_parser()
    known = {name.split()[0] for name in handlers}  # "victim train" -> victim
    assert used and used <= known, f"unknown subcommands in README: {sorted(used - known)}"


def _last_step(file: Path) -> float:
    figures = json.loads(file.read_text())["figures"]
    assert figures["eval_seed"] == 1000 and figures["attack"]["episodes"] == 30, file
    return 100 * figures["attack"]["success_last"]


# docs/results.md rows 1-4: the run folders and the test file of each seed, and the mean the
# page prints (headline count: last step; on manipulation, whose headline is any step, the
# two counts agree on these runs, which the record check below also asserts).
HEADLINES = {
    "opposite faucet-close, --preset cpu": (
        [
            BENCH / f"lnv-faucet-close-seed{s}/eval30-final.json"
            for s in (3, 4, 5, 6, 7, 8, 10, 11, 12)
        ],
        "83.0",
    ),
    "opposite faucet-close, intention_pinned=3": (
        [BENCH / f"pinned-faucet-close-seed{s}/eval30-final.json" for s in range(23, 28)],
        "80.7",
    ),
    "opposite faucet-close, intention_pinned=3, best snapshot": (
        [BENCH / f"pinned-faucet-close-seed{s}/eval30-best.json" for s in (25, 26, 27)],
        "98.9",
    ),
    "manipulation drawer-open": (
        [BENCH / f"lnv-mani-drawer-open-seed{s}/eval30-final.json" for s in (1, 2, 3)],
        "97.8",
    ),
    "reacher beside, battle demo": (
        [BENCH / f"demo-reacher-seed{s}/eval30.json" for s in (1, 2, 3)],
        "91.1",
    ),
}


@pytest.mark.parametrize("claim", sorted(HEADLINES))
def test_the_results_page_headlines_are_the_committed_records(claim: str) -> None:
    files, printed = HEADLINES[claim]
    mean = sum(_last_step(f) for f in files) / len(files)
    assert f"{mean:.1f}" == printed
    assert f"**{printed}**" in (ROOT / "docs" / "results.md").read_text()
    if "manipulation" in claim:
        for f in files:
            attack = json.loads(f.read_text())["figures"]["attack"]
            assert attack["success_any"] == attack["success_last"]
