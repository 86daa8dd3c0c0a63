"""``thermomap verify --serve``: the report page on 127.0.0.1 with accept/reject buttons.

``GET /`` (or ``/verify.html``) returns the page (statuses as in the manifest now); ``POST /decision``
takes JSON ``{pair_id, decision: accept|reject, note}``, validates it and writes it into ``dataset.yml``
(:func:`~thermomap.verification.review.record_decision`), answering ``{pair_id, status, review}`` or
``{error}`` with status 400 / 404. Only the loopback interface is bound.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import threading
import time
from collections.abc import Callable, Sequence
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import yaml

from thermomap.acquisition.dataset import MANIFEST, Dataset
from thermomap.errors import InputError
from thermomap.report.verify_html import render_verify_html
from thermomap.verification.checks import VerifyResult, pair_status
from thermomap.verification.review import check_decision, record_decision

__all__ = ["HOST", "ReviewServer", "serve_review"]

logger = logging.getLogger(__name__)

HOST = "127.0.0.1"
MAX_BODY_BYTES = 16384


class ReviewServer(ThreadingHTTPServer):
    """The review server of one dataset (bound to 127.0.0.1)."""

    daemon_threads = True

    def __init__(
        self,
        dataset: Dataset,
        patterns: Sequence[dict[str, Any] | None],
        result: VerifyResult,
        port: int = 0,
    ) -> None:
        if not 0 <= port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {port}")
        self.dataset = dataset
        self.patterns = list(patterns)
        self.result = result
        self.decisions = 0
        super().__init__((HOST, port), _Handler)

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.server_address[1]}/"

    def page(self) -> str:
        try:
            manifest = yaml.safe_load((self.dataset.root / MANIFEST).read_text(encoding="utf-8"))
            status = {
                str(e.get("id")): pair_status(e) for e in manifest.get("pairs", []) if isinstance(e, dict)
            }
        except (OSError, yaml.YAMLError, AttributeError) as err:
            logger.warning("cannot re-read the manifest: %s", err)
            status = {}
        checks = tuple(
            dataclasses.replace(c, status=status.get(c.pair_id, c.status)) for c in self.result.checks
        )
        result = dataclasses.replace(self.result, checks=checks)
        return render_verify_html(self.dataset, self.patterns, result, serve=True)


class _Handler(BaseHTTPRequestHandler):
    server: ReviewServer

    def log_message(self, format: str, *args: Any) -> None:
        logger.debug("%s %s", self.address_string(), format % args)

    def _send(self, code: int, body: bytes, content_type: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, code: int, payload: dict[str, Any]) -> None:
        self._send(code, json.dumps(payload).encode("utf-8"), "application/json")

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0].split("#", 1)[0]
        if path in ("/", "/verify.html"):
            self._send(HTTPStatus.OK, self.server.page().encode("utf-8"), "text/html; charset=utf-8")
        else:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no such page {path}"})

    def do_POST(self) -> None:
        if self.path.split("?", 1)[0] != "/decision":
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no such endpoint {self.path}"})
            return
        try:
            length = int(self.headers.get("Content-Length", "0"))
        except ValueError:
            length = -1
        if not 0 < length <= MAX_BODY_BYTES:
            self._json(HTTPStatus.BAD_REQUEST, {"error": f"body must be 1..{MAX_BODY_BYTES} bytes"})
            return
        try:
            payload = json.loads(self.rfile.read(length).decode("utf-8"))
            pair_id, decision, note = check_decision(payload)
        except (ValueError, UnicodeDecodeError) as err:
            self._json(HTTPStatus.BAD_REQUEST, {"error": str(err)})
            return
        except RecursionError:  # e.g. [[[[...]]]]: json nests one Python frame a level
            self._json(HTTPStatus.BAD_REQUEST, {"error": "JSON nested too deeply"})
            return
        try:
            entry = record_decision(self.server.dataset.root, pair_id, decision, note)
        except InputError as err:
            self._json(HTTPStatus.NOT_FOUND, {"error": err.reason})
            return
        self.server.decisions += 1
        logger.info("pair %s: %s (%s)", pair_id, decision, note)
        self._json(HTTPStatus.OK, {"pair_id": pair_id, "status": entry["status"], "review": entry["review"]})


def serve_review(
    server: ReviewServer,
    *,
    max_seconds: float | None = None,
    on_ready: Callable[[str], None] | None = None,
) -> int:
    """Serve until Ctrl-C or ``max_seconds``; return the number of decisions recorded.

    Parameters
    ----------
    server
        The server (already bound).
    max_seconds
        Stop after this long (None: until interrupted).
    on_ready
        Called with the page's URL once the server listens.
    """
    timer = None
    if max_seconds is not None:
        if max_seconds <= 0:
            raise ValueError(f"max_seconds must be > 0, got {max_seconds}")
        timer = threading.Timer(max_seconds, server.shutdown)
        timer.daemon = True
        timer.start()
    if on_ready is not None:
        on_ready(server.url)
    started = time.monotonic()
    try:
        server.serve_forever(poll_interval=0.1)
    except KeyboardInterrupt:
        logger.info("interrupted after %.0f s", time.monotonic() - started)
    finally:
        if timer is not None:
            timer.cancel()
        server.server_close()
    return server.decisions
