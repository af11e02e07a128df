"""The human teacher: a run's query rounds wait for a person labelling them on the web page.

``battle attack --teacher human`` (and ``battle pbrl``) build a :class:`HumanTeacher`. At each
query round PEBBLE calls :meth:`HumanTeacher.label`; it queues the round's pairs in the label
store (:class:`~battle.labeller.queue.HumanQueue`) with the simulator states of their steps,
then waits until every pair is answered on the page (``battle label serve RUN``), and returns
the answers; PEBBLE stores them as one round of the label store, as for any teacher. Every
click is a row of its own the moment it is given, so a labeller who closes the page and comes
back sees what remains.

A killed run: rounds the run had stored replay from the label store (PEBBLE's resume), and a
round it was waiting on when it died (or had been answered but not stored yet) stands in
for the resumed run's next round: its pairs (and every answer already given to them)
replace, in place, the pairs PEBBLE drew for that round, so no label given is lost and
nothing is asked twice. Answers stay open to undo until the run takes the round.

Simulator states: :meth:`HumanTeacher.wrap` makes the scenario's envs record their MuJoCo
state (:func:`sim_state`: qpos, qvel and the mocap bodies Meta-World's arm follows; the
reacher's target is part of its qpos) before each step; the teacher hands PEBBLE's episode
store a source that finds the state of an observation, so clips of only the queried segments
are rendered later, by the page.
"""

from __future__ import annotations

import sys
import time
import weakref
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from battle.envs.scenarios import Scenario
from battle.errors import BattleError
from battle.labeller.queue import HumanQueue
from battle.preferences.segments import SegmentPairs


def sim_state(env: gym.Env) -> np.ndarray:
    """The MuJoCo state of ``env``: qpos, qvel, mocap positions and orientations."""
    data: Any = env.unwrapped.data  # type: ignore[attr-defined]
    parts = (data.qpos, data.qvel, data.mocap_pos, data.mocap_quat)
    return np.concatenate([np.asarray(p, dtype=np.float64).ravel() for p in parts])


def set_sim_state(env: gym.Env, state: np.ndarray) -> None:
    """Put ``env``'s simulator in ``state`` (from :func:`sim_state`) and recompute positions."""
    import mujoco

    base: Any = env.unwrapped
    data, model = base.data, base.model
    sizes = (model.nq, model.nv, 3 * model.nmocap, 4 * model.nmocap)
    if int(np.sum(sizes)) != state.size:
        raise BattleError(f"a simulator state of size {state.size} does not fit this env")
    cuts = np.cumsum(sizes)[:-1]
    qpos, qvel, mpos, mquat = np.split(np.asarray(state, dtype=np.float64), cuts)
    data.qpos[:], data.qvel[:] = qpos, qvel
    if model.nmocap:
        data.mocap_pos[:] = mpos.reshape(-1, 3)
        data.mocap_quat[:] = mquat.reshape(-1, 4)
    mujoco.mj_forward(model, data)


class StateRecorder(gym.Wrapper):
    """Keeps the simulator state (and observation) from before the last step."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.before: tuple[np.ndarray, np.ndarray] | None = None
        """(observation, state) before the last step."""
        self._now: tuple[np.ndarray, np.ndarray] | None = None

    def _record(self, obs: Any) -> None:
        self._now = (np.asarray(obs, dtype=np.float32).ravel(), sim_state(self.env))

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._record(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        self.before = self._now
        out = self.env.step(action)
        self._record(out[0])
        return out


class HumanTeacher:
    """Labels come from a person on the page; :meth:`label` waits for them."""

    def __init__(self, run_dir: Path, scenario: Scenario, poll_s: float = 0.25) -> None:
        self.run_dir, self.scenario, self.poll_s = run_dir, scenario, poll_s
        self.queue: HumanQueue | None = None
        """The run's queue, opened by :meth:`attach` (when the run has made its folder)."""
        self.recorders: weakref.WeakSet[StateRecorder] = weakref.WeakSet()
        self.segment = 0
        self._pebble: Any = None
        self.announced = False

    # --- wiring -----------------------------------------------------------------------------

    def wrap(self, scenario: Scenario) -> Scenario:
        """``scenario`` whose envs record their simulator states for this teacher."""
        make = scenario.make_base_env

        def make_recorded(seed: int) -> gym.Env:
            env = StateRecorder(make(seed))
            self.recorders.add(env)
            return env

        return replace(scenario, make_base_env=make_recorded)

    def state_of(self, obs: np.ndarray) -> np.ndarray | None:
        """The state before the step that observed ``obs`` in one of the recorded envs."""
        flat = np.asarray(obs, dtype=np.float32).ravel()
        for rec in list(self.recorders):
            if rec.before is not None and np.array_equal(rec.before[0], flat):
                return rec.before[1]
        return None

    def attach(self, pebble: Any) -> None:
        """Called by :class:`~battle.preferences.pebble.Pebble` with itself: record states,
        tell the page what the run is, and keep episode numbers past the queue's."""
        self._pebble = pebble
        self.queue = HumanQueue(self.run_dir)
        self.segment = int(pebble.config.segment)
        pebble.episodes.state_source = self.state_of
        sc = self.scenario
        self.queue.set_meta(
            description=sc.description or sc.video_label,
            scenario=sc.name,
            task=sc.task,
            options=sc.options,
            budget=int(pebble.config.max_feedback),
            per_round=int(pebble.config.queries_per_round),
            segment=self.segment,
        )
        queued = [int(n.split(":")[0]) for q in self.queue.queries() for n in (q.seg0, q.seg1)]
        pebble.episodes.completed = max(pebble.episodes.completed, max(queued, default=-1) + 1)

    # --- a round ----------------------------------------------------------------------------

    def label(self, pairs: SegmentPairs) -> np.ndarray:
        if self.queue is None:
            raise BattleError("the human teacher labels only inside a run (PEBBLE attaches it)")
        round_ = int(self._pebble.labels.rounds)
        ids = self._take_over(pairs)
        fresh = np.arange(len(ids), len(pairs))
        if fresh.size:
            new = pairs.take(fresh)
            states = self._states(new)
            ids += self.queue.add_batch(new, round_, states)
        if not self.announced:
            print(f"waiting for labels: run `battle label serve {self.run_dir}`", file=sys.stderr)
            self.announced = True
        while True:
            if self.queue.labels_for(ids) is not None:  # the page answered every one
                self.queue.close_queries(ids)  # no more answers or undos: the run takes them
                labels = self.queue.labels_for(ids)  # an undo may have come just before
                if labels is not None:
                    return labels
                self.queue.close_queries(ids, "open")
            time.sleep(self.poll_s)

    def _states(self, pairs: SegmentPairs) -> tuple[Any, Any]:
        eps = self._pebble.episodes
        k = pairs.first.obs.shape[1]
        return eps.segment_states(pairs.first.ids, k), eps.segment_states(pairs.second.ids, k)

    def _take_over(self, pairs: SegmentPairs) -> list[int]:
        """Put a dead run's open queries in place of the first of ``pairs``; their ids."""
        assert self.queue is not None
        stored = self._stored_names()
        # open: the dead run waited on them; done but not stored: it died between the two
        live = [q for q in self.queue.queries() if q.status in ("open", "done")]
        orphans = [q for q in live if (q.seg0, q.seg1) not in stored]
        self.queue.close_queries([q.id for q in orphans], "open")  # answerable again
        k = pairs.first.obs.shape[1]
        ids = [q.id for q in orphans[: len(pairs)]]
        if ids:
            old = self.queue.pairs_of(ids)
            if old.first.obs.shape[1:] != pairs.first.obs.shape[1:] or old.first.obs.shape[1] != k:
                raise BattleError("the queued queries do not fit this run's segments")
            for mine, theirs in ((pairs.first, old.first), (pairs.second, old.second)):
                for key in ("obs", "act", "rew", "ids"):
                    getattr(mine, key)[: len(ids)] = getattr(theirs, key)
        self.queue.close_queries([q.id for q in orphans[len(pairs) :]], "superseded")
        return ids

    def _stored_names(self) -> set[tuple[str, str]]:
        return {(str(r["seg0"]), str(r["seg1"])) for r in self._pebble.labels.records()}


def human_teacher(run_dir: Path, scenario: Scenario) -> tuple[Scenario, HumanTeacher]:
    """``--teacher human``: the teacher and the scenario whose envs record states for it."""
    teacher = HumanTeacher(run_dir, scenario)
    return teacher.wrap(scenario), teacher
