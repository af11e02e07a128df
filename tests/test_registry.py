"""The method registry: one entry makes a method known to specs, sweeps, compare, loading and
the report; unknown names list the registered ones; the registry imports no higher layer."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import torch

from battle.attacks.base import RandomAttack
from battle.attacks.controls import control_loader, control_trainer
from battle.attacks.registry import (
    METHODS,
    Method,
    get_method,
    method_of_record,
    register,
    report_label,
)
from battle.attacks.rl_config import RLAttackConfig, rl_attack_preset
from battle.attacks.saved import load_attack
from battle.attacks.threat import ThreatModel
from battle.cli.compare import CompareArgs, compare
from battle.errors import BattleError
from battle.experiments import expand, run_sweep, spec_from_dict
from battle.report.report import build_report
from battle.utils.checkpoint import read_json

SPEC = {
    "name": "fake",
    "scenarios": ["opposite"],
    "tasks": ["door-unlock"],
    "methods": ["fake-push", "random"],
    "seeds": [0],
    "labels": [0, 32],
    "preset": "tiny",
    "oracle": True,
}


class PushAttack:
    """A fake attack: the whole budget along +1 in every coordinate, every step."""

    def __init__(self, threat: ThreatModel, obs_dim: int) -> None:
        self.threat, self.obs_dim = threat, obs_dim

    def delta(self, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        return torch.ones_like(obs)

    def save(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)


def _push(config: RLAttackConfig, obs_dim: int) -> PushAttack:
    return PushAttack(config.threat, obs_dim)


@pytest.fixture
def fake() -> Iterator[Method]:
    """The fake method, registered in one place for the test, removed afterwards."""
    method = register(
        Method(
            name="fake-push",
            label="Fake push",
            summary="A constant push along +1 (a test method)",
            config=lambda preset, oracle: rl_attack_preset(preset),
            train=control_trainer("fake-push", _push),
            load=control_loader(_push, RLAttackConfig),
            learns=False,
            oracle=False,
        )
    )
    yield method
    del METHODS[method.name]


def test_unknown_method_names_list_the_registry() -> None:
    with pytest.raises(BattleError, match="unknown method 'fake-push'") as info:
        get_method("fake-push")
    assert all(name in str(info.value) for name in METHODS)
    with pytest.raises(BattleError, match="unknown method 'fake-push'; valid: battle, "):
        spec_from_dict(SPEC)
    with pytest.raises(BattleError, match="unknown method 'fake-push'; valid: battle, "):
        CompareArgs(methods="fake-push").method_list()
    with pytest.raises(BattleError, match="already registered"):
        register(METHODS["sa-rl"])


def test_a_method_registered_once_runs_everywhere(fake: Method, tmp_path: Path) -> None:
    spec = spec_from_dict(SPEC)  # the spec accepts it
    runs = [r for r in expand(spec) if r.method == "fake-push"]
    assert len(runs) == 1 and not runs[0].oracle and runs[0].labels == 0  # it learns nothing
    sweep = tmp_path / "sweep"
    result = run_sweep(spec, sweep)  # the executor trains it
    assert result["failed"] == {} and set(result["runs"].values()) == {"ran"}
    record = read_json(sweep / runs[0].name / "result.json")
    assert record["method"] == "fake-push" and record["labels_used"] == 0
    _, victim, attack = load_attack(sweep / runs[0].name)  # it loads back with its loader
    assert isinstance(attack, PushAttack) and attack.obs_dim == victim.obs_dim
    assert attack.threat.eps == 0.1
    random_run = next(r for r in expand(spec) if r.method == "random")
    assert isinstance(load_attack(sweep / random_run.name)[2], RandomAttack)
    md = build_report(sweep).read_text()  # the report names it by its label
    assert "| Fake push | 0.1 | - | 1 |" in md and "| scenario | task | Fake push | random |" in md

    out = tmp_path / "compare"
    args = CompareArgs(methods="fake-push", seeds="0", preset="tiny", out=str(out), test_episodes=1)
    rows = compare(args)
    assert [r["method"] for r in rows["rows"]] == ["Fake push"]
    assert "| Fake push | 1 |" in (out / "comparison.md").read_text()
    assert "| Fake push |" in build_report(out).read_text()  # no run.json: from the record


@pytest.mark.parametrize(
    ("record", "method"),
    [
        ({"method": "battle", "switches": {"weighting": True, "intention": "pebble"}}, "battle"),
        ({"method": "battle", "switches": {"weighting": False}}, "battle-no-weighting"),
        ({"method": "battle", "switches": {"combined": False}}, "battle-no-combined"),
        ({"method": "battle", "switches": {"intention": "none"}}, "battle-no-intention"),
        ({"method": "battle", "switches": {"intention": "expert"}}, "battle-expert"),
        ({"method": "pa-ad", "switches": {"actor": "fgsm"}}, "pa-ad"),
        ({"method": "retired-method"}, "retired-method"),
    ],
)
def test_method_of_a_record_outside_a_sweep(record: dict[str, Any], method: str) -> None:
    assert method_of_record(record) == method


def test_report_labels() -> None:
    assert report_label("sa-rl", oracle=True) == "sa-rl (oracle)"
    assert report_label("random", oracle=True) == "random"  # a control has no oracle
    assert report_label("retired-method") == "retired-method"


def test_the_registry_imports_no_higher_layer() -> None:
    code = (
        "import sys, battle.attacks.registry, battle.attacks.saved\n"
        "bad = [m for m in sys.modules if m.startswith(('battle.experiments', "
        "'battle.report', 'battle.cli'))]\n"
        "print(bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
