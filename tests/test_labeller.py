"""The human labeller: simulator states in the query pool, the queue, the page's server, a
killed run that resumes with its labels, and a tiny attack labelled in a real browser."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from battle.envs.scenarios import make_scenario
from battle.errors import BattleError
from battle.labeller.queue import HumanQueue
from battle.labeller.server import make_server
from battle.labeller.teacher import HumanTeacher, set_sim_state, sim_state
from battle.preferences.segments import EpisodeStore, SegmentPairs
from battle.preferences.teachers import FileTeacher

CHROMIUM = Path("/usr/bin/chromium")
BATTLE = Path(sys.executable).with_name("battle")
RUN_ARGS = ["attack", "--preset", "tiny", "--teacher", "human", "--no-progress"]
"""A tiny Meta-World attack (faucet-close) whose queries come in rounds of 8."""


# --- simulator states ---------------------------------------------------------------------


def _fill(store: EpisodeStore, episodes: int, length: int) -> None:
    for e in range(episodes):
        for t in range(length):
            obs = np.full(store.obs_dim, 100 * e + t, np.float32)
            store.add(obs, np.zeros(store.act_dim), 0.0, t == length - 1)


def test_episode_store_keeps_states_per_step_and_saves_them(tmp_path: Path) -> None:
    store = EpisodeStore(2, 1, max_episodes=2)
    store.state_source = lambda obs: np.array([obs[0], -obs[0], 7.0])
    _fill(store, 3, 5)  # the first episode falls out of the FIFO, and its states with it
    assert sorted(store.states) == [1, 2]
    states = store.segment_states(np.array([[2, 1], [1, 0]]), 3)
    assert states is not None and states.shape == (2, 3, 3)
    np.testing.assert_array_equal(states[0, :, 0], [201, 202, 203])
    np.testing.assert_array_equal(states[1, :, 1], [-100, -101, -102])
    assert store.segment_states(np.array([[0, 0]]), 3) is None  # dropped episode
    store.save(tmp_path / "ep.safetensors")
    again = EpisodeStore(2, 1, max_episodes=2)
    again.load(tmp_path / "ep.safetensors")
    np.testing.assert_array_equal(again.states[2], store.states[2])


def test_episode_store_without_a_state_source_is_unchanged(tmp_path: Path) -> None:
    store = EpisodeStore(2, 1)
    _fill(store, 2, 4)
    assert store.states == {} and store.segment_states(np.array([[0, 0]]), 2) is None
    store.save(tmp_path / "ep.safetensors")
    from safetensors.numpy import load_file

    assert "states" not in load_file(str(tmp_path / "ep.safetensors"))


def test_sim_state_restores_the_observation_of_a_recorded_step() -> None:
    scenario = make_scenario("reacher", "beside")
    teacher = HumanTeacher(Path("unused"), scenario)
    env = teacher.wrap(scenario).make_env(3)
    obs, _ = env.reset(seed=3)
    for _ in range(4):
        before = obs
        obs, *_ = env.step(env.action_space.sample())
    state = teacher.state_of(before)  # the state of the step that observed `before`
    assert state is not None
    other = scenario.make_env(9)
    other.reset(seed=9)
    set_sim_state(other, state)
    np.testing.assert_allclose(other.unwrapped._get_obs(), before, atol=1e-5)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(sim_state(other), state)
    assert teacher.state_of(obs + 1.0) is None


# --- the queue ----------------------------------------------------------------------------


def _pairs(n: int, k: int = 3, first_episode: int = 0) -> SegmentPairs:
    store = EpisodeStore(2, 1)
    store.completed = first_episode
    _fill(store, 4, 6)
    return store.cut_pairs(n, k, np.random.default_rng(0))


def test_queue_one_answer_per_query_undo_and_export(tmp_path: Path) -> None:
    queue = HumanQueue(tmp_path)
    pairs = _pairs(3)
    ids = queue.add_batch(pairs, 0, (None, None))
    queue.click(ids[0], "left", "tab-a")
    with pytest.raises(BattleError, match="already answered"):  # a second tab, same query
        queue.click(ids[0], "right", "tab-b")
    queue.click(ids[1], "skip", "tab-b")
    assert queue.labels_for(ids) is None  # one still unanswered
    queue.click(ids[2], "right", "tab-a")
    assert queue.undo("tab-a") == ids[2]
    assert queue.undo("tab-a") == ids[0]
    with pytest.raises(BattleError, match="nothing to undo"):
        queue.undo("tab-a")
    queue.click(ids[0], "equal", "tab-a")
    queue.click(ids[2], "left", "tab-a")
    labels = queue.labels_for(ids)
    assert labels is not None
    np.testing.assert_array_equal(labels, [0.5, np.nan, 0.0])
    clicks = queue._db.execute("SELECT COUNT(*) FROM human_clicks").fetchone()[0]
    assert clicks == 7  # one row per click, undos included
    queue.close_queries(ids)
    with pytest.raises(BattleError, match="handed to the run"):
        queue.click(ids[1], "left", "tab-c")
    # out in the file teacher's format, and back in: the same labels
    out = tmp_path / "answers.jsonl"
    assert queue.export_jsonl(out) == 3
    np.testing.assert_array_equal(FileTeacher(out).label(pairs), [0.5, np.nan, 0.0])


def test_import_answers_open_queries_from_a_file_teacher_file(tmp_path: Path) -> None:
    from battle.cli.label import LabelImportArgs, import_labels

    queue = HumanQueue(tmp_path)
    ids = queue.add_batch(_pairs(3), 0, (None, None))
    queries = queue.queries()
    lines = [
        {"seg0": queries[0].seg0, "seg1": queries[0].seg1, "label": 1},
        {"seg0": queries[1].seg1, "seg1": queries[1].seg0, "label": 0},  # swapped: 1 - y
        {"seg0": queries[2].seg0, "seg1": queries[2].seg1, "label": 0, "digest": "0" * 16},
    ]
    path = tmp_path / "in.jsonl"
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))
    result = import_labels(LabelImportArgs(run=str(tmp_path), labels_file=str(path)))
    assert result["figures"] == {"open": 3, "answered": 2}  # the wrong digest matches nothing
    assert queue.answers() == {ids[0]: 1.0, ids[1]: 1.0}


# --- the server ---------------------------------------------------------------------------


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[str, str, HumanQueue, list[int]]]:
    queue = HumanQueue(tmp_path)
    queue.set_meta(description="do the thing", budget=10)
    ids = queue.add_batch(_pairs(3), 0, (None, None))
    (tmp_path / "secret.txt").write_text("not for the page")
    server, app, url = make_server(tmp_path)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base, token = url.split("/?token=")
    yield base, token, queue, ids
    server.shutdown()
    server.server_close()
    app.close()
    queue.close()


def _http(url: str, body: dict[str, Any] | None = None) -> tuple[int, Any]:
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def test_server_refuses_requests_without_the_token(served: Any) -> None:
    base, token, *_ = served
    for path in ("/", "/static/app.js", "/api/state?tab=a", "/clip/1/0"):
        assert _http(base + path)[0] == 403
        assert _http(base + path + ("&" if "?" in path else "?") + "token=wrong")[0] == 403
    assert _http(base + "/api/answer", {"query": 1, "choice": "left", "tab": "a"})[0] == 403
    status, page = _http(f"{base}/?token={token}")
    assert status == 200 and b"app.js" in page


def test_server_serves_no_file_outside_its_own(served: Any) -> None:
    base, token, *_ = served
    for path in (
        "/../secret.txt",
        "/static/../secret.txt",
        "/static/%2e%2e/secret.txt",
        "/clip/../../secret.txt",
        "/clip/1/..%2f..%2fsecret.txt",
        "/labels.sqlite",
        "//etc/passwd",
        "/static/../../../../etc/passwd",
    ):
        status, body = _http(f"{base}{path}?token={token}")
        assert status == 404, path
        assert b"not for the page" not in body and b"root:" not in body


def test_two_tabs_get_different_queries_and_cannot_answer_one_twice(served: Any) -> None:
    base, token, queue, _ = served

    def state(tab: str) -> dict[str, Any]:
        status, body = _http(f"{base}/api/state?tab={tab}&token={token}")
        assert status == 200
        return dict(json.loads(body))

    a, b = state("a"), state("b")
    assert a["description"] == "do the thing" and a["budget"] == 10
    assert a["query"]["id"] != b["query"]["id"]  # each tab holds its own query
    first = {"query": a["query"]["id"], "choice": "left", "tab": "a"}
    assert _http(f"{base}/api/answer?token={token}", first)[0] == 200
    status, body = _http(f"{base}/api/answer?token={token}", dict(first, tab="b", choice="right"))
    assert status == 409 and b"already answered" in body
    assert queue.answers() == {a["query"]["id"]: 0.0}
    assert _http(f"{base}/api/answer?token={token}", {"query": "x"})[0] == 400


# --- runs that wait for a person ----------------------------------------------------------


def _start_run(out: Path, labels: int) -> subprocess.Popen[str]:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.Popen(
        [str(BATTLE), *RUN_ARGS, "--labels", str(labels), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )


def _wait_open(out: Path, proc: subprocess.Popen[str], count: int, timeout: float = 300) -> None:
    """Until the run has queued ``count`` queries in all."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (out / "labels.sqlite").is_file():
            with sqlite3.connect(out / "labels.sqlite") as db:
                try:
                    n = db.execute("SELECT COUNT(*) FROM human_queries").fetchone()[0]
                except sqlite3.OperationalError:
                    n = 0
            if n >= count:
                return
        if proc.poll() is not None:
            raise AssertionError(f"the run stopped: {proc.stdout.read() if proc.stdout else ''}")
        time.sleep(0.2)
    raise AssertionError(f"the run queued fewer than {count} queries in {timeout} s")


def _stored(out: Path) -> list[tuple[str, str, float | None]]:
    with sqlite3.connect(out / "labels.sqlite") as db:
        return db.execute("SELECT seg0, seg1, label FROM queries ORDER BY id").fetchall()


def _answer_open(queue: HumanQueue, limit: int, choices: list[str]) -> dict[tuple[str, str], str]:
    given = {}
    answered = queue.answers()
    for query in [q for q in queue.queries("open") if q.id not in answered][:limit]:
        choice = choices[len(given) % len(choices)]
        queue.click(query.id, choice, "script")
        given[(query.seg0, query.seg1)] = choice
    return given


VALUE = {"left": 0.0, "right": 1.0, "equal": 0.5, "skip": None}


def test_a_killed_run_resumes_with_every_label_given(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _start_run(out, 16)  # two rounds
    try:
        _wait_open(out, proc, 8)
        queue = HumanQueue(out, create=False)
        given = _answer_open(queue, 8, ["left", "right", "equal", "skip"])
        _wait_open(out, proc, 16)  # round 1 stored, the run waits on round 2
        given.update(_answer_open(queue, 3, ["right"]))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc = _start_run(out, 16)  # the same command resumes it
        deadline = time.monotonic() + 300
        while proc.poll() is None and time.monotonic() < deadline:
            given.update(_answer_open(queue, 8, ["left"]))
            time.sleep(0.3)
        assert proc.returncode == 0, proc.stdout.read() if proc.stdout else ""
        queue.close()
    finally:
        if proc.poll() is None:
            proc.kill()
    stored = _stored(out)
    assert len(stored) == 16 and len(given) == 16  # nothing asked twice, nothing lost
    for seg0, seg1, label in stored:
        assert label == VALUE[given[(seg0, seg1)]]
    assert (out / "result.json").is_file()


# --- a real browser -----------------------------------------------------------------------


def _browser() -> Any:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("browser test needs Playwright: .venv/bin/pip install playwright")
    if not CHROMIUM.is_file():
        pytest.skip(f"browser test needs Debian's chromium at {CHROMIUM}: apt-get install chromium")
    return sync_playwright


KEYS = {"ArrowLeft": "left", "ArrowRight": "right", "ArrowDown": "equal", "s": "skip"}


def test_a_tiny_attack_labelled_by_keyboard_in_a_browser(tmp_path: Path) -> None:
    sync_playwright = _browser()
    out = tmp_path / "run"
    proc = _start_run(out, 8)  # one round, then the attack trains on it to the end
    server = app = None
    try:
        _wait_open(out, proc, 1)
        server, app, url = make_server(out)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        given: dict[str, str] = {}  # query id -> the choice its last key gave
        keys = list(KEYS)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 760, "height": 640})
            page.goto(url)
            undone = False
            while True:
                page.wait_for_function(
                    "['query', 'done'].includes(document.body.dataset.state)", timeout=120_000
                )
                if page.evaluate("document.body.dataset.state") == "done":
                    break
                query = page.evaluate("document.body.dataset.query")
                shot = os.environ.get("BATTLE_LABELLER_SCREENSHOT")
                if shot and len(given) == 3:
                    page.wait_for_timeout(400)  # a few frames into the clips
                    page.screenshot(path=shot)
                key = keys[len(given) % len(keys)]
                page.keyboard.press(key)
                given[query] = KEYS[key]
                if not undone:  # take the first answer back and give another
                    page.wait_for_function(f"document.body.dataset.query !== '{query}'")
                    page.keyboard.press("u")
                    page.wait_for_function(f"document.body.dataset.query === '{query}'")
                    page.keyboard.press("ArrowRight")
                    given[query], undone = "right", True
                page.wait_for_function(
                    f"document.body.dataset.query !== '{query}' || "
                    "document.body.dataset.state !== 'query'"
                )
            browser.close()
        assert proc.wait(timeout=120) == 0, proc.stdout.read() if proc.stdout else ""
    finally:
        if proc.poll() is None:
            proc.kill()
        if server is not None and app is not None:
            server.shutdown()
            server.server_close()
            app.close()
    queue = HumanQueue(out, create=False)
    names = {str(q.id): (q.seg0, q.seg1) for q in queue.queries()}
    by_names = {names[q]: VALUE[c] for q, c in given.items()}
    stored = _stored(out)
    assert len(stored) == 8 and len(given) == 8
    for seg0, seg1, label in stored:
        assert label == by_names[(seg0, seg1)]
    undo_rows = queue._db.execute("SELECT COUNT(*) FROM human_clicks WHERE kind='undo'")
    assert undo_rows.fetchone()[0] == 1
    result = json.loads((out / "result.json").read_text())
    assert result["labels_used"] == 8  # the attack learnt from these labels only
