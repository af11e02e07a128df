"""Time to the next pair on the labelling page (writes benchmarks/labeller/latency.md).

Queues one round of 8 queries of 50-step Meta-World segments (the cpu preset's length; random
actions in faucet-close) with their simulator states in a fresh run folder, serves it, and
labels it over HTTP as the page does: ask ``/api/state`` for the next pair, fetch both clips.
Measured per pair, from the answer to the second clip fetched:

* ``cold``: answering at once, so every pair is rendered while the labeller waits;
* ``watching``: answering after watching each pair for WATCH seconds, so the render thread
  has the rest of the round ready (what a person sees).

Run: MUJOCO_GL=egl .venv/bin/python benchmarks/labeller/latency.py [WATCH]
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

from battle.envs.scenarios import make_scenario
from battle.labeller.queue import HumanQueue
from battle.labeller.server import make_server
from battle.labeller.teacher import HumanTeacher
from battle.preferences.segments import EpisodeStore

SEGMENT, PAIRS = 50, 8


def queue_round(run: Path) -> None:
    scenario = make_scenario("opposite", "faucet-close")
    teacher = HumanTeacher(run, scenario)
    env = teacher.wrap(scenario).make_env(0)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    store = EpisodeStore(obs_dim, act_dim)
    store.state_source = teacher.state_of
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, _ = env.reset(seed=int(rng.integers(1000)))
        for t in range(120):
            act = rng.uniform(-1, 1, act_dim)
            nxt, _, _, _, info = env.step(act)
            store.add(obs, act, float(info["target_reward"]), t == 119)
            obs = nxt
    pairs = store.cut_pairs(PAIRS, SEGMENT, rng)
    states = (
        store.segment_states(pairs.first.ids, SEGMENT),
        store.segment_states(pairs.second.ids, SEGMENT),
    )
    queue = HumanQueue(run)
    queue.set_meta(
        description=scenario.description,
        scenario=scenario.name,
        task=scenario.task,
        options=scenario.options,
        budget=PAIRS,
        per_round=PAIRS,
        segment=SEGMENT,
    )
    queue.add_batch(pairs, 0, states)
    queue.close()


def label_round(run: Path, watch: float) -> tuple[float, list[float]]:
    """Seconds from the server's start to the first pair, and per later pair."""
    started = time.perf_counter()
    server, app, url = make_server(run)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base, token = url.split("/?token=")

    def get(path: str) -> bytes:
        sep = "&" if "?" in path else "?"
        with urllib.request.urlopen(f"{base}{path}{sep}token={token}", timeout=60) as r:
            return bytes(r.read())

    def next_pair() -> int | None:
        state = json.loads(get("/api/state?tab=bench"))
        if state["query"] is None:
            return None
        q = int(state["query"]["id"])
        get(f"/clip/{q}/0"), get(f"/clip/{q}/1")
        return q

    q, first, times = next_pair(), time.perf_counter() - started, []
    while q is not None:
        time.sleep(watch)
        body = json.dumps({"query": q, "choice": "left", "tab": "bench"}).encode()
        request = urllib.request.Request(f"{base}/api/answer?token={token}", data=body)
        t0 = time.perf_counter()
        urllib.request.urlopen(request, timeout=60).read()
        q = next_pair()
        if q is not None:
            times.append(time.perf_counter() - t0)
    server.shutdown()
    server.server_close()
    app.close()
    return first, times


def main() -> None:
    watch = float(sys.argv[1]) if len(sys.argv) > 1 else 3.0
    rows = []
    for name, wait in (("cold", 0.0), ("watching", watch)):
        with tempfile.TemporaryDirectory() as tmp:
            queue_round(Path(tmp))
            first, times = label_round(Path(tmp), wait)
            rows.append((name, wait, first, times))
    lines = [
        "# Labelling page: time to the next pair",
        "",
        "`MUJOCO_GL=egl .venv/bin/python benchmarks/labeller/latency.py "
        f"{watch:g}` on {platform.machine()}, {os.cpu_count()} CPU(s), "
        f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}, {time.strftime('%Y-%m-%d')}, "
        f"load average {os.getloadavg()[0]:.1f} at the end (other jobs shared the CPUs).",
        "",
        f"One round of {PAIRS} pairs of {SEGMENT}-step faucet-close segments (17 frames per "
        "clip: every 3rd step, 160x160, no shadows or reflections). Per pair: from posting the "
        "answer to having both clips of the next pair (`/api/state` + 2 JPEG fetches), over "
        f"the {PAIRS - 1} pairs after the first.",
        "",
        "| labeller | first pair after server start (s) | next pair median (s) | max (s) |",
        "|---|---|---|---|",
    ]
    for name, wait, first, times in rows:
        who = "answers at once (every pair rendered cold)" if wait == 0 else f"watches {wait:g} s"
        lines.append(
            f"| {name}: {who} | {first:.2f} | {statistics.median(times):.3f} | {max(times):.3f} |"
        )
    text = "\n".join(lines) + "\n"
    Path(__file__).with_name("latency.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
