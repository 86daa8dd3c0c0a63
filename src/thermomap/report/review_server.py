"""``thermomap verify --serve``: the report page on 127.0.0.1 with accept/reject buttons.

``GET /?token=T`` (or ``/verify.html?token=T``) returns the page, built once when the server starts;
``GET /status?token=T`` the pairs' statuses as in the manifest now (the page asks for them when it loads);
``POST /decision`` with the header ``X-Thermomap-Token: T`` takes JSON ``{pair_id, decision: accept|reject,
note}``, validates it and writes it into ``dataset.yml`` (:func:`~thermomap.verification.review.record_decision`,
locked across processes), answering ``{pair_id, status, review}`` or ``{error}`` with status 400 / 404.

Only the loopback interface is bound, and every request must show that it comes from the page: the token
``T`` is made anew for each server and printed in its URL only; a ``Host`` other than
``127.0.0.1:PORT`` / ``localhost:PORT`` (DNS rebinding) and an ``Origin`` other than the page's own
(a cross-site form or script) are refused with 403, as is a request without the token. Bodies are at most
16 KiB of JSON nested at most 4 deep.
"""

from __future__ import annotations

import dataclasses
import hmac
import json
import logging
import secrets
import threading
import time
import urllib.parse
from collections.abc import Callable, Sequence
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import yaml

from thermomap.acquisition.dataset import MANIFEST, Dataset
from thermomap.errors import InputError
from thermomap.report.verify_html import SERVE_TOKEN_SLOT, render_verify_html
from thermomap.verification.checks import VerifyResult, pair_status
from thermomap.verification.review import check_decision, record_decision

__all__ = ["HOST", "TOKEN_HEADER", "ReviewServer", "json_depth", "serve_review"]

logger = logging.getLogger(__name__)

HOST = "127.0.0.1"
MAX_BODY_BYTES = 16384
MAX_JSON_DEPTH = 4
TOKEN_HEADER = "X-Thermomap-Token"


def json_depth(text: str) -> int:
    """The deepest nesting of ``[`` / ``{`` in JSON ``text`` (strings skipped), without parsing it."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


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
        self.token = secrets.token_urlsafe(24)
        super().__init__((HOST, port), _Handler)
        port_s = str(self.server_address[1])
        self.hosts = frozenset({f"{HOST}:{port_s}", f"localhost:{port_s}"})
        self.origins = frozenset(f"http://{h}" for h in self.hosts)
        checks = tuple(
            dataclasses.replace(c, status=s)
            for c, s in zip(result.checks, self._statuses_as(result), strict=True)
        )
        page = render_verify_html(
            dataset, self.patterns, dataclasses.replace(result, checks=checks), serve=True
        )
        self._page = page.replace(SERVE_TOKEN_SLOT, self.token).encode("utf-8")  # built once

    @property
    def base_url(self) -> str:
        """The server's root, without the token."""
        return f"http://{HOST}:{self.server_address[1]}/"

    @property
    def url(self) -> str:
        """The page's URL with this session's token (the one to open)."""
        return f"{self.base_url}?token={self.token}"

    def page(self) -> bytes:
        """The page (built when the server started; the statuses it shows are refreshed by ``/status``)."""
        return self._page

    def _statuses_as(self, result: VerifyResult) -> list[str]:
        now = self.statuses()
        return [now.get(c.pair_id, c.status) for c in result.checks]

    def statuses(self) -> dict[str, str]:
        """Every pair's status as in the manifest now."""
        try:
            manifest = yaml.safe_load((self.dataset.root / MANIFEST).read_text(encoding="utf-8"))
            return {
                str(e.get("id")): pair_status(e) for e in manifest.get("pairs", []) if isinstance(e, dict)
            }
        except (OSError, yaml.YAMLError, AttributeError) as err:
            logger.warning("cannot re-read the manifest: %s", err)
            return {c.pair_id: c.status for c in self.result.checks}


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

    def _refused(self, token: str | None) -> str | None:
        """Why this request is not from the page (None: it is)."""
        host = self.headers.get("Host")
        if host not in self.server.hosts:
            return f"Host {host!r} is not this server (only {HOST} and localhost)"
        origin = self.headers.get("Origin")
        if origin is not None and origin not in self.server.origins:
            return f"Origin {origin!r} is not this server's page"
        if token is None or not hmac.compare_digest(token.encode(), self.server.token.encode()):
            return "missing or wrong session token (open the URL thermomap verify printed)"
        return None

    def _query_token(self) -> str | None:
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(self.path).query)
        return query.get("token", [None])[-1]

    def do_GET(self) -> None:
        path = urllib.parse.urlsplit(self.path).path
        refused = self._refused(self._query_token())
        if refused is not None:
            self._json(HTTPStatus.FORBIDDEN, {"error": refused})
        elif path in ("/", "/verify.html"):
            self._send(HTTPStatus.OK, self.server.page(), "text/html; charset=utf-8")
        elif path == "/status":
            self._json(HTTPStatus.OK, {"statuses": self.server.statuses()})
        else:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no such page {path}"})

    def do_POST(self) -> None:
        refused = self._refused(self.headers.get(TOKEN_HEADER))
        if refused is not None:
            self._json(HTTPStatus.FORBIDDEN, {"error": refused})
            return
        if self.path.split("?", 1)[0] != "/decision":
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no such endpoint {self.path}"})
            return
        if self.headers.get_content_type() != "application/json":
            self._json(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, {"error": "Content-Type must be application/json"})
            return
        try:
            length = int(self.headers.get("Content-Length", "0"))
        except ValueError:
            length = -1
        if not 0 < length <= MAX_BODY_BYTES:
            self._json(HTTPStatus.BAD_REQUEST, {"error": f"body must be 1..{MAX_BODY_BYTES} bytes"})
            return
        try:
            text = self.rfile.read(length).decode("utf-8")
            if json_depth(text) > MAX_JSON_DEPTH:
                raise RecursionError
            payload = json.loads(text)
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
