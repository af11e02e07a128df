"""Run a sweep's grid: one folder per run, finished runs skipped, crashes recorded.

Each :class:`~battle.experiments.spec.RunSpec` runs into ``out_dir/<run.name>`` (inline when
``workers == 1``, else in a process pool, or as ray tasks). A folder with ``result.json`` is
skipped; an unfinished one resumes (the attack trainers resume their folder). A run that
raises writes ``failed.json`` (error and traceback) and the others go on; a later sweep
retries it. ``out_dir/.sweep.lock`` (the owner's pid, created with ``O_EXCL``) refuses a
second concurrent sweep into the same folder; a lock left by a dead process is taken over.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from battle.attacks.registry import RunSettings, train_method
from battle.errors import BattleError
from battle.experiments.spec import RunSpec, SweepSpec, expand
from battle.utils.artefacts import claim_folder
from battle.utils.checkpoint import read_json, write_json
from battle.utils.threads import check_workers

LOCK_NAME = ".sweep.lock"
EXECUTORS = ("local", "ray")


def run_settings(run: RunSpec) -> RunSettings:
    """What ``run`` changes in its method's preset: seed, oracle, label budget and eps."""
    return RunSettings(seed=run.seed, oracle=run.oracle, labels=run.labels, eps=run.eps)


def run_method(run: RunSpec, run_dir: Path, progress: bool = False) -> None:
    """Train (or evaluate) one run into ``run_dir`` with its registered method; raises on
    failure."""
    from battle.envs import make_scenario

    scenario = make_scenario(run.scenario, run.task)
    if run.victim:
        scenario = replace(scenario, victim=run.victim)
    train_method(run.method, scenario, run.preset, run_settings(run), run_dir, progress)


def _record_failure(run_dir: Path, run: RunSpec, error: str, trace: str) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(
        run_dir / "failed.json",
        {"run": run.name, "error": error, "traceback": trace, "time": time.time()},
    )


def execute_run(run: RunSpec, out_dir: str, progress: bool = False) -> tuple[str, str, str]:
    """Run one grid point into ``out_dir/<run.name>``: (name, status, error text).

    Status is ``ran``, ``skipped`` (result.json exists) or ``failed`` (``failed.json`` holds
    the error and its traceback). Never raises for a failing run.
    """
    run_dir = Path(out_dir) / run.name
    if (run_dir / "result.json").is_file():
        return run.name, "skipped", ""
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / "run.json", asdict(run))
    try:
        run_method(run, run_dir, progress)
        if not (run_dir / "result.json").is_file():
            raise BattleError(f"{run.name} finished without writing result.json")
    except Exception as e:
        error = f"{type(e).__name__}: {e}"
        _record_failure(run_dir, run, error, traceback.format_exc())
        return run.name, "failed", error
    (run_dir / "failed.json").unlink(missing_ok=True)
    return run.name, "ran", ""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def sweep_lock(out_dir: Path) -> Iterator[Path]:
    """Hold ``out_dir/.sweep.lock`` (this pid) for the block; refuse a live owner's lock."""
    path = out_dir / LOCK_NAME
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                text = path.read_text().strip()
                age = time.time() - path.stat().st_mtime
            except FileNotFoundError:
                continue
            pid = int(text) if text.isdigit() else None
            if (pid is not None and _pid_alive(pid)) or (pid is None and age < 10):
                raise BattleError(
                    f"another sweep (pid {pid or '?'}) is running into {out_dir}; "
                    f"wait for it, or delete {path} if that process is gone"
                ) from None
            path.unlink(missing_ok=True)  # stale: its owner is dead
            continue
        with os.fdopen(fd, "w") as f:
            f.write(str(os.getpid()))
        break
    else:
        raise BattleError(f"could not take the sweep lock {path}")
    try:
        yield path
    finally:
        path.unlink(missing_ok=True)


def _run_local(
    todo: list[RunSpec], out: Path, workers: int, progress: bool
) -> list[tuple[str, str, str]]:
    if workers <= 1:
        return [execute_run(run, str(out), progress) for run in todo]
    results = []
    from battle.utils.threads import set_worker_threads

    with ProcessPoolExecutor(
        max_workers=workers, initializer=set_worker_threads, initargs=(workers,)
    ) as pool:
        futures = {pool.submit(execute_run, run, str(out), False): run for run in todo}
        for future in as_completed(futures):
            run = futures[future]
            try:
                results.append(future.result())
            except Exception as e:  # the worker died (e.g. killed for memory)
                error = f"{type(e).__name__}: {e}"
                _record_failure(out / run.name, run, error, traceback.format_exc())
                results.append((run.name, "failed", error))
    return results


RAY_SYSTEM_CONFIG = {"worker_niceness": 0}
"""Ray settings of a local instance this package starts. Ray runs its workers at nice 15
by default, and a run at nice 15 beside any busy process gets a few percent of a core (a
tiny sweep run took 320 s instead of about 20 s beside two other jobs on 2 cores)."""


def _run_ray(
    todo: list[RunSpec], out: Path, num_cpus: float, num_gpus: float, address: str
) -> list[tuple[str, str, str]]:
    """One ray task per run; a local ray instance is started (and stopped) without ``address``
    (its workers at the niceness of :data:`RAY_SYSTEM_CONFIG`).

    On a cluster every node needs battle installed and ``out`` on a shared file system.
    """
    try:
        import ray
    except ImportError:
        raise BattleError("the ray executor needs ray: pip install 'battle[ray]'") from None
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(include_dashboard=False, log_to_driver=False, _system_config=RAY_SYSTEM_CONFIG)
    try:
        remote: Any = ray.remote(num_cpus=num_cpus, num_gpus=num_gpus)(execute_run)
        refs = [(run, remote.remote(run, str(out), False)) for run in todo]
        results = []
        for run, ref in refs:
            try:
                name, state, error = ray.get(ref)
                results.append((str(name), str(state), str(error)))
            except Exception as e:  # the task or its worker died
                error = f"{type(e).__name__}: {e}"
                _record_failure(out / run.name, run, error, traceback.format_exc())
                results.append((run.name, "failed", error))
        return results
    finally:
        if started:
            ray.shutdown()


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    workers: int = 1,
    executor: str = "local",
    progress: bool = False,
    num_cpus: float = 1.0,
    num_gpus: float = 0.0,
    address: str = "",
    command: str = "",
) -> dict[str, Any]:
    """Run every grid point of ``spec`` into ``out_dir`` (see the module docstring).

    Returns ``runs`` (name -> ran, skipped or failed), ``failed`` (name -> error text),
    ``out`` and ``wall_clock_s``. ``num_cpus`` and ``num_gpus`` (a fraction shares a GPU)
    are each ray task's resource request; ``address`` names a running ray cluster (empty:
    start a local instance for this sweep). ``command`` (the command line that ran it) goes
    into ``sweep.json`` for the report, appended to the commands of earlier calls into the
    same folder (``commands``, oldest first), so a folder filled over several calls (other
    methods, other seeds) names all of them.
    """
    if executor not in EXECUTORS:
        raise BattleError(f"unknown executor {executor!r}; valid: {', '.join(EXECUTORS)}")
    if executor == "local":
        check_workers(workers)
    elif workers < 1:
        raise BattleError(f"workers must be >= 1, got {workers}")
    if num_cpus <= 0 or num_gpus < 0:
        raise BattleError(f"num_cpus must be > 0 and num_gpus >= 0, got {num_cpus}, {num_gpus}")
    runs = expand(spec)
    out = Path(out_dir)
    claim_folder(out, "sweep", has_force=False)  # never over a run, victim or comparison
    out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    with sweep_lock(out):
        commands = _command_history(out / "sweep.json", command)
        info = {
            "spec": asdict(spec),
            "runs": [r.name for r in runs],
            "command": command,
            "commands": commands,
        }
        write_json(out / "sweep.json", info)
        status: dict[str, str] = {}
        todo = []
        for run in runs:
            if (out / run.name / "result.json").is_file():
                status[run.name] = "skipped"
            else:
                todo.append(run)
        if executor == "ray":
            results = _run_ray(todo, out, num_cpus, num_gpus, address) if todo else []
        else:
            results = _run_local(todo, out, workers, progress)
    failed = {name: error for name, state, error in results if state == "failed"}
    status.update({name: state for name, state, _ in results})
    return {
        "runs": {r.name: status[r.name] for r in runs},
        "failed": failed,
        "out": str(out),
        "wall_clock_s": round(time.time() - started, 1),
    }


def _command_history(sweep_file: Path, command: str) -> list[str]:
    """Earlier calls' command lines from ``sweep_file`` (if any), then ``command``."""
    earlier: list[str] = []
    if sweep_file.is_file():
        info = read_json(sweep_file)
        earlier = [str(c) for c in info.get("commands", [info.get("command", "")]) if c]
    if command and (not earlier or earlier[-1] != command):
        earlier.append(command)
    return earlier
