"""Sweep specifications: a TOML grid of scenarios x tasks x methods x seeds x labels x eps.

A spec file holds only the keys of :class:`SweepSpec`: the main grid, optionally a
``[labels_by_task]`` table (a label budget per task instead of ``labels``) and ``[[also]]``
tables (further grids over the same scenarios and tasks that replace some of methods, seeds,
labels, eps and oracle, e.g. the oracle baselines on one seed)::

    name = "figure5_opposite_cpu"
    scenarios = ["opposite"]
    tasks = "all"
    methods = ["battle", "sa-rl", "pa-ad"]
    seeds = [0, 1, 2]
    preset = "cpu"

    [labels_by_task]
    window-close = 1000
    ...

    [[also]]
    methods = ["sa-rl", "pa-ad"]
    oracle = true
    seeds = [0]

Every problem (an unknown key, method, task, scenario or preset, a bad value, an empty grid, a
label budget below one query batch or beyond what the preset's schedule can ask, a victim whose
model card fails its own task) raises :class:`~battle.errors.BattleError` naming the offender
before anything runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import tomllib

from battle.attacks.registry import get_method
from battle.envs import TASKS, available_scenarios, make_scenario
from battle.errors import BattleError
from battle.preferences.pebble_config import PEBBLE_PRESETS, check_preset
from battle.utils.checkpoint import read_json
from battle.victims.store import resolve_victim


@dataclass(frozen=True)
class Grid:
    """A further grid of a spec (a TOML ``[[also]]`` table): the main grid with these keys
    replaced (None: the main grid's)."""

    methods: tuple[str, ...] | None = None
    """Methods of this grid."""
    seeds: tuple[int, ...] | None = None
    """Seeds of this grid."""
    labels: tuple[int, ...] | None = None
    """Label budgets of this grid (not with the spec's ``labels_by_task``)."""
    eps: tuple[float, ...] | None = None
    """Threat-model budgets of this grid."""
    oracle: bool | None = None
    """Whether this grid's learned methods use the true target reward."""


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
    labels_by_task: dict[str, int] = field(default_factory=dict)
    """A label budget per task (TOML table ``[labels_by_task]``, ``task = budget``) instead of
    ``labels``: every task of the spec needs one (the paper's Figure 5 budgets)."""
    victim: str = ""
    """The victim of every run: a zoo name or victim folder, ``{task}`` replaced by each task
    (e.g. ``benchmarks/victims/sac300k-{task}-seed1``); empty: each scenario's own (the zoo's)."""
    min_victim_success: float = 0.9
    """Least own-task success (any step, over its episodes) the model card of every
    scenario's victim must report; 0 turns the check off. A victim without a card passes."""
    also: tuple[Grid, ...] = ()
    """Further grids over the same scenarios and tasks (TOML ``[[also]]`` tables)."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise BattleError("spec key 'name' must be a non-empty string")
        for key in ("scenarios", "tasks", "methods", "seeds", "labels", "eps"):
            if not getattr(self, key):
                raise BattleError(f"empty grid: spec key {key!r} has no values")
        _check_values("scenario", self.scenarios, tuple(available_scenarios()))
        victims = _check_tasks(self.scenarios, self.tasks, self.victim)
        for method in self.methods:
            get_method(method)  # an unknown name lists the registered ones
        check_preset(self.preset)
        if any(isinstance(s, bool) or not isinstance(s, int) for s in self.seeds):
            raise BattleError(f"spec key 'seeds' must hold integers, got {list(self.seeds)}")
        if any(isinstance(n, bool) or not isinstance(n, int) or n < 0 for n in self.labels):
            raise BattleError(f"spec key 'labels' must hold integers >= 0, got {list(self.labels)}")
        self._check_labels_by_task()
        _check_budgets(self.preset, [*self.labels, *self.labels_by_task.values()])
        if any(isinstance(e, bool) or not isinstance(e, int | float) or e < 0 for e in self.eps):
            raise BattleError(f"spec key 'eps' must hold numbers >= 0, got {list(self.eps)}")
        if not isinstance(self.oracle, bool):
            raise BattleError(f"spec key 'oracle' must be true or false, got {self.oracle!r}")
        minimum = self.min_victim_success
        if (
            isinstance(minimum, bool)
            or not isinstance(minimum, int | float)
            or not 0 <= minimum <= 1
        ):
            raise BattleError(f"spec key 'min_victim_success' must be in [0, 1], got {minimum!r}")
        if minimum > 0:
            for (scenario, task), victim in victims.items():
                _check_victim(scenario, task, victim, float(minimum))
        for i, grid in enumerate(self.also):
            if not isinstance(grid, Grid):
                raise BattleError(f"spec key 'also' must hold tables, got {grid!r}")
            try:
                self.with_grid(grid)
            except BattleError as exc:
                raise BattleError(f"[[also]] table {i + 1}: {exc}") from None

    def _check_labels_by_task(self) -> None:
        budgets = self.labels_by_task
        if not budgets:
            return
        if not isinstance(budgets, dict):
            raise BattleError(f"spec key 'labels_by_task' must be a table, got {budgets!r}")
        if self.labels != (0,):
            raise BattleError("give 'labels' or 'labels_by_task', not both")
        extra = [t for t in budgets if t not in self.tasks]
        missing = [t for t in self.tasks if t not in budgets]
        if extra or missing:
            raise BattleError(
                f"labels_by_task must name exactly the spec's tasks: unknown {extra}, "
                f"missing {missing}"
            )
        bad = {t: n for t, n in budgets.items() if isinstance(n, bool) or not isinstance(n, int)}
        if bad or any(n < 1 for n in budgets.values()):
            raise BattleError(f"labels_by_task must hold integers >= 1, got {budgets}")

    def with_grid(self, grid: Grid) -> SweepSpec:
        """The main grid with ``grid``'s keys replaced (checked like a spec of its own)."""
        changes = {f.name: getattr(grid, f.name) for f in fields(Grid)}
        return replace(self, also=(), **{k: v for k, v in changes.items() if v is not None})

    def grids(self) -> tuple[SweepSpec, ...]:
        """The main grid, then each ``[[also]]`` grid, each as a spec without ``also``."""
        return (replace(self, also=()), *(self.with_grid(g) for g in self.also))

    def victim_of(self, task: str) -> str:
        """The spec's victim for ``task`` ("": the scenario's own)."""
        return self.victim.replace("{task}", task)

    def budget(self, task: str, labels: int) -> int:
        """The label budget of a run of ``task`` on the grid's budget ``labels``."""
        return self.labels_by_task.get(task, labels)


def _check_tasks(
    scenarios: tuple[str, ...], tasks: tuple[str, ...], victim: str = ""
) -> dict[tuple[str, str], Any]:
    """Every task must fit every scenario (the scenario's factory checks it; nothing runs)
    and a given ``victim`` (``{task}`` replaced) must resolve.

    Returns the victim reference of every (scenario, task)."""
    if not isinstance(victim, str):
        raise BattleError(f"spec key 'victim' must be a string, got {victim!r}")
    if victim and len(tasks) > 1 and "{task}" not in victim:
        raise BattleError(
            f"spec key 'victim' {victim!r} must contain {{task}}: the spec has {len(tasks)} tasks"
        )
    victims = {}
    for scenario in scenarios:
        for task in tasks:
            try:
                victims[scenario, task] = make_scenario(scenario, task).victim
            except BattleError as exc:
                raise BattleError(f"task {task!r} of scenario {scenario!r}: {exc}") from None
            if victim:
                ref = victim.replace("{task}", task)
                try:
                    resolve_victim(ref)
                except BattleError as exc:
                    raise BattleError(f"spec key 'victim' for task {task!r}: {exc}") from None
                victims[scenario, task] = ref
    return victims


def _check_budgets(preset: str, budgets: list[int]) -> None:
    """Each budget (0: the preset's) is one query batch at least and within the schedule."""
    pebble = PEBBLE_PRESETS[preset]
    batch = pebble.queries_per_round
    small = sorted({n for n in budgets if 0 < n < batch})
    if small:
        raise BattleError(
            f"label budget(s) {small} below one query batch ({batch}) of preset {preset!r}"
        )
    rounds = max(0, (pebble.total_steps - pebble.first_query_step) // pebble.feedback_every + 1)
    most = rounds * batch
    large = sorted({n for n in budgets if n > most})
    if large:
        raise BattleError(
            f"label budget(s) {large} beyond what preset {preset!r} can ask: {rounds} rounds "
            f"of {batch} in {pebble.total_steps} env steps, {most} labels at most"
        )


def victim_card(victim: Any) -> dict[str, Any]:
    """The model card (``card.json``) of a victim reference (a zoo name or a victim folder,
    see :func:`battle.victims.store.resolve_victim`); {} for none or an object."""
    if not isinstance(victim, str | Path):
        return {}
    try:
        _, folder = resolve_victim(victim)
    except BattleError:
        return {}
    card = folder / "card.json"
    return dict(read_json(card)) if card.is_file() else {}


def _check_victim(scenario: str, task: str, victim: Any, minimum: float) -> None:
    own = victim_card(victim).get("eval", {}).get("own", {})
    success = own.get("success_any")
    if isinstance(success, int | float) and success < minimum:
        raise BattleError(
            f"victim {str(victim)!r} of {scenario} {task} solves its own task in "
            f"{100 * success:.0f}% of {own.get('episodes', '?')} episodes by its model card, "
            f"below min_victim_success {100 * minimum:.0f}%"
        )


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
    victim: str = ""
    """The victim (zoo name or folder); empty: the scenario's own."""

    @property
    def name(self) -> str:
        """The run folder's stable name (every grid coordinate in it)."""
        oracle = "-oracle" if self.oracle else ""
        return (
            f"{self.scenario}-{self.task}-{self.method}{oracle}"
            f"-eps{self.eps:g}-labels{self.labels}-seed{self.seed}"
        )


_LIST_KEYS = ("scenarios", "tasks", "methods", "seeds", "labels", "eps")


def _lists(values: dict[str, Any]) -> dict[str, Any]:
    """Grid keys as tuples (a TOML list, or one scalar)."""
    for key in _LIST_KEYS:
        if key in values:
            value = values[key]
            values[key] = tuple(value) if isinstance(value, list | tuple) else (value,)
    return values


def _grid(data: Any, source: str) -> Grid:
    if not isinstance(data, dict):
        raise BattleError(f"{source}: 'also' must be [[also]] tables, got {data!r}")
    known = {f.name for f in fields(Grid)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise BattleError(
            f"{source}: unknown key(s) {unknown} in an [[also]] table; valid: "
            f"{', '.join(sorted(known))}"
        )
    return Grid(**_lists(dict(data)))


def spec_from_dict(data: dict[str, Any], source: str = "spec") -> SweepSpec:
    """Build a spec from a parsed TOML table (lists for grid keys, or one scalar each)."""
    known = {f.name for f in fields(SweepSpec)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise BattleError(f"{source}: unknown key(s) {unknown}; valid: {', '.join(sorted(known))}")
    if "name" not in data:
        raise BattleError(f"{source}: missing key 'name'")
    values: dict[str, Any] = _lists(dict(data))
    if values.get("tasks") in ("all", ("all",)):
        values["tasks"] = TASKS
    also = data.get("also", [])
    values["also"] = tuple(_grid(g, source) for g in (also if isinstance(also, list) else [also]))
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
    """Every run of every grid, in order, without duplicates (the untrained controls ignore
    labels and oracle)."""
    runs: dict[str, RunSpec] = {}
    for grid in spec.grids():
        for scenario in grid.scenarios:
            for task in grid.tasks:
                for run in _grid_runs(grid, scenario, task):
                    runs.setdefault(run.name, run)
    if not runs:
        raise BattleError(f"spec {spec.name!r}: empty grid")
    return list(runs.values())


def _grid_runs(grid: SweepSpec, scenario: str, task: str) -> list[RunSpec]:
    runs = []
    for method in grid.methods:
        entry = get_method(method)
        for labels in grid.labels if entry.learns else (0,):
            for eps in grid.eps:
                for seed in grid.seeds:
                    runs.append(
                        RunSpec(
                            scenario=scenario,
                            task=task,
                            method=method,
                            seed=seed,
                            labels=grid.budget(task, labels) if entry.learns else 0,
                            eps=float(eps),
                            preset=grid.preset,
                            oracle=grid.oracle and entry.oracle,
                            victim=grid.victim_of(task),
                        )
                    )
    return runs


def spec_methods(spec: SweepSpec) -> tuple[str, ...]:
    """The methods of all the spec's grids, in order."""
    return tuple(dict.fromkeys(m for g in spec.grids() for m in g.methods))


def spec_seeds(spec: SweepSpec) -> tuple[int, ...]:
    """The seeds of all the spec's grids, in order."""
    return tuple(dict.fromkeys(s for g in spec.grids() for s in g.seeds))


def restrict(
    spec: SweepSpec, methods: tuple[str, ...] = (), seeds: tuple[int, ...] = ()
) -> SweepSpec:
    """``spec`` with only ``methods`` and ``seeds`` (empty: all) in each grid; a grid left
    empty drops out. Each name must be in some grid (see :func:`spec_methods`)."""
    kept = []
    for grid in spec.grids():
        chosen = tuple(m for m in grid.methods if not methods or m in methods)
        numbers = tuple(s for s in grid.seeds if not seeds or s in seeds)
        if chosen and numbers:
            kept.append(replace(grid, methods=chosen, seeds=numbers))
    if not kept:
        raise BattleError(f"spec {spec.name!r}: no run left with methods {methods}, seeds {seeds}")
    first, *rest = kept
    also = (Grid(g.methods, g.seeds, g.labels, g.eps, g.oracle) for g in rest)
    return replace(first, also=tuple(also))


def shipped_specs() -> list[Path]:
    """The spec files shipped with the package (``battle/experiments/specs/*.toml``)."""
    return sorted((Path(__file__).parent / "specs").glob("*.toml"))
