"""``sweep`` and ``report``: run a TOML grid of attacks into a folder, then tabulate and plot it.

``sweep`` expands the spec (every error before anything runs), then runs each grid point
into ``out/<run name>`` (finished runs skipped, crashed ones recorded in ``failed.json``,
one sweep per folder at a time) and writes the report. ``report`` rebuilds ``report.md``,
``report.html`` and the curve PNGs of a sweep folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from battle.attacks.registry import get_method
from battle.errors import BattleError
from battle.experiments.executor import run_sweep
from battle.experiments.spec import SweepSpec, expand, load_spec, restrict, spec_methods, spec_seeds
from battle.report.report import build_report


@dataclass(frozen=True)
class SweepArgs:
    """Run every grid point of a sweep spec (TOML), skipping finished runs, then report."""

    spec: str = ""
    """Path of the sweep spec (e.g. src/battle/experiments/specs/figure5_opposite_cpu.toml)."""
    out: str = ""
    """Folder of the runs and the report; empty: runs/sweeps/<spec name>."""
    workers: int = 1
    """Runs at a time (processes; 1 runs inline)."""
    executor: Literal["local", "ray"] = "local"
    """local (a process pool) or ray (one ray task per run; needs ray)."""
    num_cpus: float = 1.0
    """CPUs each ray task asks for (ray executor only)."""
    num_gpus: float = 0.0
    """GPUs each ray task asks for; a fraction such as 0.25 shares one (ray executor only)."""
    address: str = ""
    """Address of a running ray cluster, e.g. ray://head:10001 or auto; empty: start a local
    ray instance for this sweep (ray executor only)."""
    only_methods: str = ""
    """Run only these of the spec's methods (comma-separated; empty: all). The other runs
    stay in the grid for a later call: finished ones are skipped then."""
    only_seeds: str = ""
    """Run only these of the spec's seeds (comma-separated; empty: all)."""
    progress: bool = False
    """Show each run's progress bars (workers=1 only)."""
    dry_run: bool = False
    """Only list the grid's runs."""


@dataclass(frozen=True)
class ReportArgs:
    """Rebuild report.md, report.html and the curve plots of a sweep folder."""

    sweep_dir: str = ""
    """The sweep's folder (its run folders hold result.json or failed.json)."""


def sweep(args: SweepArgs) -> dict[str, Any]:
    """Load and expand the spec, run it (unless ``dry_run``), write the report."""
    spec = _subset(load_spec(args.spec), args.only_methods, args.only_seeds)
    runs = expand(spec)
    out = Path(args.out) if args.out else Path("runs/sweeps") / spec.name
    if args.dry_run:
        return {"spec": spec.name, "out": str(out), "runs": {r.name: "planned" for r in runs}}
    result = run_sweep(
        spec,
        out,
        workers=args.workers,
        executor=args.executor,
        progress=args.progress,
        num_cpus=args.num_cpus,
        num_gpus=args.num_gpus,
        address=args.address,
        command=_command_line(args, out),
    )
    finished = [n for n, s in result["runs"].items() if s != "failed"]
    result["report"] = str(build_report(out)) if finished or result["failed"] else None
    result["spec"] = spec.name
    return result


def _subset(spec: SweepSpec, methods: str, seeds: str) -> SweepSpec:
    """``spec`` restricted to some of its methods and seeds (each must be in the spec)."""
    if methods:
        chosen = tuple(get_method(m.strip()).name for m in methods.split(",") if m.strip())
        extra = [m for m in chosen if m not in spec_methods(spec)]
        if extra:
            raise BattleError(
                f"--only-methods {extra} not in the spec's {list(spec_methods(spec))}"
            )
        spec = restrict(spec, methods=chosen)
    if seeds:
        try:
            numbers = tuple(int(x) for x in seeds.split(",") if x.strip())
        except ValueError:
            raise BattleError(f"bad --only-seeds {seeds!r}; use e.g. 0,1") from None
        extra_seeds = [n for n in numbers if n not in spec_seeds(spec)]
        if extra_seeds:
            raise BattleError(
                f"--only-seeds {extra_seeds} not in the spec's {list(spec_seeds(spec))}"
            )
        spec = restrict(spec, seeds=numbers)
    return spec


def _command_line(args: SweepArgs, out: Path) -> str:
    line = f"battle sweep {args.spec} --out {out} --executor {args.executor}"
    line += f" --workers {args.workers}" if args.executor == "local" else ""
    line += f" --only-methods {args.only_methods}" if args.only_methods else ""
    return line + (f" --only-seeds {args.only_seeds}" if args.only_seeds else "")


def format_sweep(r: dict[str, Any]) -> str:
    """Counts of ran, skipped and failed runs, the failures' errors and the report's path."""
    counts: dict[str, int] = {}
    for state in r["runs"].values():
        counts[state] = counts.get(state, 0) + 1
    summary = ", ".join(f"{n} {state}" for state, n in sorted(counts.items()))
    lines = [f"sweep {r['spec']} into {r['out']}: {len(r['runs'])} runs ({summary})"]
    if r.get("dry_run") or all(s == "planned" for s in r["runs"].values()):
        lines += [f"  {name}" for name in r["runs"]]
    for name, error in r.get("failed", {}).items():
        lines.append(f"  FAILED {name}: {error}")
    if r.get("report"):
        lines.append(f"report: {r['report']}")
    return "\n".join(lines)


def report(args: ReportArgs) -> dict[str, Any]:
    """Build the report of ``args.sweep_dir``."""
    md = build_report(args.sweep_dir)
    return {"report": str(md), "html": str(md.with_suffix(".html"))}


def format_report(r: dict[str, Any]) -> str:
    """The report's paths."""
    return f"report: {r['report']}\nhtml: {r['html']}"


@dataclass(frozen=True)
class AnalyseArgs:
    """Figure 7 for one BATTLE run: h_w's weights of the trajectories of every adversary
    snapshot (t-SNE by snapshot and success), a heat map of weights over gripper positions
    and, with --compare, the states each run explored."""

    run: str = ""
    """A BATTLE run folder (with snapshots/, saved at each in-training evaluation)."""
    compare: str = ""
    """A second run folder (e.g. --intention none) for the exploration plot; empty: none."""
    out: str = ""
    """Folder of the plots and weighting.json; empty: <run>/analysis."""
    episodes: int = 4
    """Episodes rolled out per snapshot."""
    seed: int = 0
    """Seed of the rollouts and of t-SNE."""


def analyse(args: AnalyseArgs) -> dict[str, Any]:
    """Run :func:`battle.report.weighting.analyse_weighting` on ``args.run``."""
    from battle.report.weighting import analyse_weighting

    run = Path(args.run)
    out = Path(args.out) if args.out else run / "analysis"
    compare = Path(args.compare) if args.compare else None
    return analyse_weighting(run, out, args.episodes, args.seed, compare)


def format_analysis(r: dict[str, Any]) -> str:
    """Mean weight and success per snapshot, then the plots' paths."""
    lines = ["snapshot step  success  mean h_w"]
    for row in r["snapshots"]:
        lines.append(
            f"{row['snapshot_step']:>13}  {100 * row['success']:6.0f}%  {row['mean_weight']:.3f}"
        )
    return "\n".join(lines + [f"plot: {p}" for p in r["plots"]])
