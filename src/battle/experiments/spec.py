"""Sweep specifications: a TOML grid of scenarios x tasks x methods x seeds x labels x eps.

A spec file holds only the keys of :class:`SweepSpec`; every problem (an unknown key, method,
task, scenario or preset, a bad value, an empty grid, a label budget below one query batch)
raises :class:`~battle.errors.BattleError` naming the offender before anything runs.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import tomllib

from battle.attacks.registry import get_method
from battle.envs import TASKS, available_scenarios, make_scenario
from battle.errors import BattleError
from battle.preferences.pebble_config import PEBBLE_PRESETS, check_preset


@dataclass(frozen=True)
class SweepSpec:
    """A grid of attack runs: every scenario x task x method x label budget x eps x seed."""

    name: str
    """Name of the sweep (report titles)."""
    scenarios: tuple[str, ...] = ("opposite",)
    """Registered scenario families (manipulation, opposite, reacher, ...)."""
    tasks: tuple[str, ...] = TASKS
    """Tasks of every scenario (a TOML list, or "all" for the paper's eight Meta-World tasks;
    reacher: reach, beside)."""
    methods: tuple[str, ...] = ("battle", "sa-rl", "pa-ad", "random")
    """Methods of :mod:`battle.attacks.registry`: battle, its Table 2 ablations
    (battle-no-weighting, battle-no-combined, battle-no-intention), sa-rl, pa-ad and the
    untrained controls random and random-net."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Seeds (one run per seed of every grid point)."""
    labels: tuple[int, ...] = (0,)
    """Label budgets of the learned methods; 0 keeps the preset's (Random uses none)."""
    eps: tuple[float, ...] = (0.1,)
    """Threat-model budgets (L-inf radius on raw observations)."""
    preset: str = "cpu"
    """paper, cpu, demo or tiny (each method's preset of that name)."""
    oracle: bool = False
    """Learned methods use the teacher's true target reward instead of preferences."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise BattleError("spec key 'name' must be a non-empty string")
        for key in ("scenarios", "tasks", "methods", "seeds", "labels", "eps"):
            if not getattr(self, key):
                raise BattleError(f"empty grid: spec key {key!r} has no values")
        _check_values("scenario", self.scenarios, tuple(available_scenarios()))
        _check_tasks(self.scenarios, self.tasks)
        for method in self.methods:
            get_method(method)  # an unknown name lists the registered ones
        check_preset(self.preset)
        if any(isinstance(s, bool) or not isinstance(s, int) for s in self.seeds):
            raise BattleError(f"spec key 'seeds' must hold integers, got {list(self.seeds)}")
        if any(isinstance(n, bool) or not isinstance(n, int) or n < 0 for n in self.labels):
            raise BattleError(f"spec key 'labels' must hold integers >= 0, got {list(self.labels)}")
        batch = PEBBLE_PRESETS[self.preset].queries_per_round
        small = [n for n in self.labels if 0 < n < batch]
        if small:
            raise BattleError(
                f"label budget(s) {small} below one query batch ({batch}) of preset {self.preset!r}"
            )
        if any(isinstance(e, bool) or not isinstance(e, int | float) or e < 0 for e in self.eps):
            raise BattleError(f"spec key 'eps' must hold numbers >= 0, got {list(self.eps)}")
        if not isinstance(self.oracle, bool):
            raise BattleError(f"spec key 'oracle' must be true or false, got {self.oracle!r}")


def _check_tasks(scenarios: tuple[str, ...], tasks: tuple[str, ...]) -> None:
    """Every task must fit every scenario (the scenario's factory checks it; nothing runs)."""
    for scenario in scenarios:
        for task in tasks:
            try:
                make_scenario(scenario, task)
            except BattleError as exc:
                raise BattleError(f"task {task!r} of scenario {scenario!r}: {exc}") from None


def _check_values(kind: str, values: tuple[Any, ...], valid: tuple[str, ...]) -> None:
    bad = [v for v in values if v not in valid]
    if bad:
        raise BattleError(f"unknown {kind}(s) {bad}; valid: {', '.join(valid)}")


@dataclass(frozen=True)
class RunSpec:
    """One point of a sweep's grid: one method, seed, budget and task."""

    scenario: str
    """Scenario family."""
    task: str
    """Task."""
    method: str
    """A method of :mod:`battle.attacks.registry`."""
    seed: int
    """Seed."""
    labels: int
    """Label budget; 0 keeps the preset's (always 0 for random)."""
    eps: float
    """Threat-model budget."""
    preset: str
    """paper, cpu, demo or tiny."""
    oracle: bool
    """Learned methods use the true target reward (always False for random)."""

    @property
    def name(self) -> str:
        """The run folder's stable name (every grid coordinate in it)."""
        oracle = "-oracle" if self.oracle else ""
        return (
            f"{self.scenario}-{self.task}-{self.method}{oracle}"
            f"-eps{self.eps:g}-labels{self.labels}-seed{self.seed}"
        )


_LIST_KEYS = ("scenarios", "tasks", "methods", "seeds", "labels", "eps")


def spec_from_dict(data: dict[str, Any], source: str = "spec") -> SweepSpec:
    """Build a spec from a parsed TOML table (lists for grid keys, or one scalar each)."""
    known = {f.name for f in fields(SweepSpec)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise BattleError(f"{source}: unknown key(s) {unknown}; valid: {', '.join(sorted(known))}")
    if "name" not in data:
        raise BattleError(f"{source}: missing key 'name'")
    values: dict[str, Any] = dict(data)
    if values.get("tasks") == "all":
        values["tasks"] = TASKS
    for key in _LIST_KEYS:
        if key in values:
            value = values[key]
            values[key] = tuple(value) if isinstance(value, list | tuple) else (value,)
    try:
        return SweepSpec(**values)
    except BattleError as e:
        raise BattleError(f"{source}: {e}") from None


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec from a TOML file."""
    path = Path(path)
    if not path.is_file():
        raise BattleError(f"no sweep spec at {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise BattleError(f"{path}: invalid TOML: {e}") from None
    return spec_from_dict(data, str(path))


def expand(spec: SweepSpec) -> list[RunSpec]:
    """Every run of the grid, in order, without duplicates (the untrained controls ignore
    labels and oracle)."""
    runs: dict[str, RunSpec] = {}
    for scenario in spec.scenarios:
        for task in spec.tasks:
            for method in spec.methods:
                entry = get_method(method)
                for labels in spec.labels if entry.learns else (0,):
                    for eps in spec.eps:
                        for seed in spec.seeds:
                            run = RunSpec(
                                scenario=scenario,
                                task=task,
                                method=method,
                                seed=seed,
                                labels=labels,
                                eps=float(eps),
                                preset=spec.preset,
                                oracle=spec.oracle and entry.oracle,
                            )
                            runs.setdefault(run.name, run)
    if not runs:
        raise BattleError(f"spec {spec.name!r}: empty grid")
    return list(runs.values())


def shipped_specs() -> list[Path]:
    """The spec files shipped with the package (``battle/experiments/specs/*.toml``)."""
    return sorted((Path(__file__).parent / "specs").glob("*.toml"))
