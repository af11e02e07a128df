"""``battle label serve RUN``: the local web page where a person labels a run's queries.

A standard-library HTTP server (threads, no dependency) bound to 127.0.0.1 by default. Every
request needs the access token printed in the page's address (``?token=``; the page keeps it
in a same-site cookie and a header): any other request gets 403. It serves only the page's
three packaged files, JSON under ``/api/`` and the clips ``/clip/<query>/<side>``, whose file
names are built from the two integers alone, so no path from a request reaches the disk.

The page asks ``/api/state`` for the next query: the first open, unanswered one no other tab
holds (a tab holds what it was shown for :data:`LEASE_S` seconds), rendered on demand by one
render thread that also renders the rest of the round ahead. Answers go to ``/api/answer``
and ``/api/undo`` (see :class:`~battle.labeller.queue.HumanQueue` for what is refused).
"""

from __future__ import annotations

import contextlib
import json
import re
import secrets
import threading
import time
from dataclasses import dataclass
from http import HTTPStatus
from http.cookies import SimpleCookie
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from battle.errors import BattleError
from battle.labeller.clips import ClipRenderer
from battle.labeller.queue import HumanQueue

LEASE_S = 30.0
"""Seconds a query shown in one tab is not offered to another."""
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/static/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/static/style.css": ("style.css", "text/css; charset=utf-8"),
}
CLIP = re.compile(r"^/clip/(\d{1,12})/([01])$")
COOKIE = "battle_token"


class RenderWorker(threading.Thread):
    """The one thread that renders clips: asked-for queries first, then the open round."""

    def __init__(self, run_dir: Path, size: int) -> None:
        super().__init__(daemon=True, name="battle-clips")
        self.run_dir, self.size = run_dir, size
        self.cond = threading.Condition()
        self.urgent: list[int] = []
        self.done: dict[int, bool] = {}
        """Rendered queries: True with clips, False without simulator states."""
        self.stop = False
        self.render_s: dict[int, float] = {}
        """Seconds each rendered query took."""

    def want(self, query: int, timeout: float = 10.0) -> bool | None:
        """Ask for ``query``'s clips and wait for them: True when rendered, False when the
        query has no simulator states, None when not rendered within ``timeout`` seconds."""
        with self.cond:
            if query not in self.done and query not in self.urgent:
                self.urgent.append(query)
                self.cond.notify_all()
            self.cond.wait_for(lambda: query in self.done or self.stop, timeout)
            return self.done.get(query)

    def run(self) -> None:
        queue = HumanQueue(self.run_dir, create=False)
        clips = ClipRenderer(self.run_dir, queue, self.size)
        try:
            with contextlib.suppress(BattleError):  # no run has described its scenario yet
                clips.warm_up()
            while not self.stop:
                with self.cond:
                    if not self.urgent:
                        self.cond.wait(0.3)
                    query = self.urgent.pop(0) if self.urgent else None
                if query is None:
                    ahead = [q.id for q in queue.queries("open") if q.id not in self.done]
                    if not ahead:
                        continue
                    query = ahead[0]
                started = time.perf_counter()
                try:
                    ok = clips.ensure(query)
                except BattleError:
                    ok = False
                with self.cond:
                    self.render_s[query] = time.perf_counter() - started
                    self.done[query] = ok
                    self.cond.notify_all()
        finally:
            clips.close()
            queue.close()


@dataclass
class LabelApp:
    """What the handlers share: the queue, the render thread, the token and the leases."""

    run_dir: Path
    token: str
    size: int = 160
    fps: int = 12

    def __post_init__(self) -> None:
        self.queue = HumanQueue(self.run_dir, create=False)
        self.clips = ClipRenderer(self.run_dir, self.queue, self.size)
        self.worker = RenderWorker(self.run_dir, self.size)
        self.lock = threading.Lock()
        self.leases: dict[int, tuple[str, float]] = {}

    def state(self, tab: str) -> dict[str, Any]:
        """What the page shows now, and the query this tab is to label (None: none open)."""
        with self.lock:
            meta = self.queue.meta()
            open_ = self.queue.queries("open")
            answers = self.queue.answers([q.id for q in open_])
            todo = [q for q in open_ if q.id not in answers]
            now = time.monotonic()
            free = [q for q in todo if self._holder(q.id, now) in (None, tab)]
            query = (free or todo)[0] if todo else None
            if query is not None:
                self.leases[query.id] = (tab, now + LEASE_S)
            stored = self.queue.stored_labels()
        out: dict[str, Any] = {
            "description": meta.get("description", ""),
            "budget": meta.get("budget"),
            "given": stored + len(answers),
            "round": {"size": len(open_), "answered": len(answers)},
            "query": None,
            "rendering": False,
        }
        if query is not None:
            has_clips = self.worker.want(query.id)
            if has_clips is None:  # still rendering: the page asks again
                out["rendering"] = True
                return out
            out["query"] = {
                "id": query.id,
                "seg0": query.seg0,
                "seg1": query.seg1,
                "clips": has_clips,
                "frames": self.clips.frames_in(query.id) if has_clips else 0,
                "fps": self.fps,
            }
        return out

    def _holder(self, query: int, now: float) -> str | None:
        lease = self.leases.get(query)
        return lease[0] if lease is not None and lease[1] > now else None

    def answer(self, body: dict[str, Any]) -> dict[str, Any]:
        with self.lock:
            self.queue.click(int(body["query"]), str(body["choice"]), str(body["tab"]))
            self.leases.pop(int(body["query"]), None)
        return {"ok": True}

    def undo(self, body: dict[str, Any]) -> dict[str, Any]:
        with self.lock:
            query = self.queue.undo(str(body["tab"]))
            self.leases[query] = (str(body["tab"]), time.monotonic() + LEASE_S)
        return {"ok": True, "query": query}

    def close(self) -> None:
        with self.worker.cond:
            self.worker.stop = True
            self.worker.cond.notify_all()
        self.queue.close()


def _asset(name: str) -> bytes:
    return resources.files("battle.labeller").joinpath("static", name).read_bytes()


class Handler(BaseHTTPRequestHandler):
    app: LabelApp
    server_version = "battle-labeller"

    def log_message(self, format: str, *args: Any) -> None:
        pass

    def _authorised(self, query: dict[str, list[str]]) -> bool:
        given = query.get("token", [""])[0] or self.headers.get("X-Battle-Token", "")
        if not given:
            cookie = SimpleCookie(self.headers.get("Cookie", ""))
            given = cookie[COOKIE].value if COOKIE in cookie else ""
        return secrets.compare_digest(given.encode(), self.app.token.encode())

    def _send(
        self, status: int, body: bytes, kind: str, extra: dict[str, str] | None = None
    ) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for key, value in (extra or {}).items():
            self.send_header(key, value)
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: int, payload: dict[str, Any]) -> None:
        self._send(status, json.dumps(payload).encode(), "application/json")

    def _start(self) -> tuple[str, dict[str, list[str]]] | None:
        url = urlsplit(self.path)
        query = parse_qs(url.query)
        if not self._authorised(query):
            self._json(HTTPStatus.FORBIDDEN, {"error": "missing or wrong access token"})
            return None
        return url.path, query

    def do_GET(self) -> None:
        start = self._start()
        if start is None:
            return
        path, query = start
        if path in STATIC:
            name, kind = STATIC[path]
            cookie = f"{COOKIE}={self.app.token}; Path=/; HttpOnly; SameSite=Strict"
            self._send(HTTPStatus.OK, _asset(name), kind, {"Set-Cookie": cookie})
        elif path == "/api/state":
            tab = query.get("tab", ["?"])[0]
            self._json(HTTPStatus.OK, self.app.state(tab))
        elif (match := CLIP.match(path)) is not None:
            clip = self.app.clips.path(int(match[1]), int(match[2]))
            if clip.is_file():
                self._send(HTTPStatus.OK, clip.read_bytes(), "image/jpeg")
            else:
                self._json(HTTPStatus.NOT_FOUND, {"error": "no such clip"})
        else:
            self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})

    def do_POST(self) -> None:
        start = self._start()
        if start is None:
            return
        path, _ = start
        actions = {"/api/answer": self.app.answer, "/api/undo": self.app.undo}
        if path not in actions:
            self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})
            return
        try:
            length = min(int(self.headers.get("Content-Length", "0")), 10_000)
            body = json.loads(self.rfile.read(length) or b"{}")
            if not isinstance(body, dict):
                raise ValueError("expected a JSON object")
            self._json(HTTPStatus.OK, actions[path](body))
        except BattleError as exc:
            self._json(HTTPStatus.CONFLICT, {"error": str(exc)})
        except (KeyError, ValueError, TypeError) as exc:
            self._json(HTTPStatus.BAD_REQUEST, {"error": f"bad request: {exc}"})


def make_server(
    run_dir: Path, host: str = "127.0.0.1", port: int = 0, token: str = "", size: int = 160
) -> tuple[ThreadingHTTPServer, LabelApp, str]:
    """The server (not started), its app and the page's address with the token."""
    try:
        import PIL  # noqa: F401 - the clips are JPEGs written with Pillow
    except ImportError:
        raise BattleError("the labelling page needs Pillow: pip install 'battle[label]'") from None
    app = LabelApp(run_dir, token or secrets.token_urlsafe(18), size)
    handler = type("BoundHandler", (Handler,), {"app": app})
    server = ThreadingHTTPServer((host, port), handler)
    server.daemon_threads = True
    app.worker.start()
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{server.server_address[1]}/?token={app.token}"
    return server, app, url
