"""``battle label serve RUN`` (the labelling page) and ``battle label import RUN FILE``."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from battle.errors import BattleError


@dataclass(frozen=True)
class LabelServeArgs:
    """Serve the page where a person labels the queries of a run started with --teacher human:
    two clips side by side, the target's description, answers by button or key (left, right,
    equal, skip, undo). Prints the page's address with its access token; Ctrl-C stops."""

    run: str = ""
    """Run folder of battle attack or battle pbrl with --teacher human."""
    host: str = "127.0.0.1"
    """Address to listen on (127.0.0.1: this machine only)."""
    port: int = 8765
    """Port to listen on (0: any free one)."""
    size: int = 160
    """Clip size in pixels (square)."""


@dataclass(frozen=True)
class LabelImportArgs:
    """Answer the open queries of a --teacher human run from a JSONL file in the file
    teacher's format (seg0, seg1, label; a digest, when given, must match the pair)."""

    run: str = ""
    """Run folder of battle attack or battle pbrl with --teacher human."""
    labels_file: str = ""
    """JSONL lines, e.g. written by battle label export RUN."""


def serve(args: LabelServeArgs) -> dict[str, Any]:
    from battle.labeller.server import make_server

    if not args.run:
        raise BattleError("give the run folder: battle label serve RUN")
    server, app, url = make_server(Path(args.run), args.host, args.port, size=args.size)
    print(f"labelling page of {args.run}: {url}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
    finally:
        server.server_close()
        app.close()
    return {"run_folder": args.run, "url": url.split("?")[0]}


def format_serve(r: dict[str, Any]) -> str:
    return f"served {r['url']} for {r['run_folder']}"


def import_labels(args: LabelImportArgs) -> dict[str, Any]:
    from battle.labeller.queue import HumanQueue, pair_arrays
    from battle.preferences.labels import float32_bytes, pair_digest
    from battle.preferences.teachers import FileTeacher

    queue = HumanQueue(Path(args.run), create=False)
    try:
        lines = FileTeacher(Path(args.labels_file), missing="skip").read()
        answered = queue.answers()
        todo = [q for q in queue.queries("open") if q.id not in answered]
        given = 0
        for query in todo:
            pair = queue.pairs_of([query.id])
            blobs = [float32_bytes(x[0]) for x in pair_arrays(pair)]
            for (a, b), order, flip in (
                ((query.seg0, query.seg1), blobs, False),
                ((query.seg1, query.seg0), blobs[2:] + blobs[:2], True),
            ):
                line = lines.get((a, b))
                if line is not None and line.digest in (None, pair_digest(*order)):
                    y = line.label
                    choice = (
                        "skip"
                        if math.isnan(y)
                        else {0.0: "left", 0.5: "equal", 1.0: "right"}[1.0 - y if flip else y]
                    )
                    queue.click(query.id, choice, "import")
                    given += 1
                    break
    finally:
        queue.close()
    return {"run_folder": args.run, "figures": {"open": len(todo), "answered": given}}


def format_import(r: dict[str, Any]) -> str:
    f = r["figures"]
    return f"answered {f['answered']} of the {f['open']} open queries of {r['run_folder']}"
