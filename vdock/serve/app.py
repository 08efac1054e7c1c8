"""The aiohttp application of ``vdock serve`` and the thread that serves it.

Every error is one JSON object ``{"error": "..."}`` with its status; the API
reads and writes no files (the console's files are read once, at start-up,
from the package).
"""

from __future__ import annotations

import asyncio
import base64
import hashlib
import json
import re
import sys
import threading
from importlib import resources
from typing import Optional

from aiohttp import web

from vdock.serve.hub import Hub, status_bytes
from vdock.serve.openapi import schema
from vdock.serve.security import SESSION_COOKIE, Guard, RateLimiter
from vdock.serve.service import DockingService, Refused

SERVICE = web.AppKey("service", DockingService)
HUB = web.AppKey("hub", Hub)
GUARD = web.AppKey("guard", Guard)
LIMITER = web.AppKey("limiter", RateLimiter)
STATIC = web.AppKey("static", dict)
MAX_BODY_BYTES = 4096
_STATIC_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".svg": "image/svg+xml"}
# the console loads nothing from elsewhere, and the browser is told to enforce it
_CSP = ("default-src 'self'; img-src 'self' data: blob:; connect-src 'self'; style-src 'self'; script-src 'self'; "
        "frame-ancestors 'none'; base-uri 'none'; form-action 'self'")


def _error(status: int, message: str, headers: Optional[dict] = None) -> web.Response:
    return web.json_response({"error": message}, status=status, headers=headers)


def _login_csp(page: bytes) -> str:
    """The login page's policy: its own inline style and script (by hash), nothing else."""
    def hashes(tag: str) -> str:
        blocks = re.findall(rb"<%s>(.*?)</%s>" % (tag.encode(), tag.encode()), page, re.S)
        return " ".join(f"'sha256-{base64.b64encode(hashlib.sha256(b).digest()).decode()}'" for b in blocks)
    return (f"default-src 'none'; style-src {hashes('style')}; script-src {hashes('script')}; connect-src 'self'; "
            "frame-ancestors 'none'; base-uri 'none'; form-action 'self'")


def _static_files() -> dict[str, tuple[bytes, str]]:
    root = resources.files("vdock.serve") / "static"
    out = {}
    for f in root.iterdir():
        ext = f.name[f.name.rfind("."):]
        if ext in _STATIC_TYPES:
            out[f.name] = (f.read_bytes(), _STATIC_TYPES[ext])
    return out


# --------------------------------------------------------------------------- middlewares
@web.middleware
async def _json_errors(request: web.Request, handler):
    try:
        return await handler(request)
    except Refused as exc:
        return _error(exc.status, str(exc))
    except web.HTTPException as exc:
        if exc.status < 400:
            raise
        return _error(exc.status, exc.reason if exc.text is None or exc.text.startswith(str(exc.status))
                      else exc.text, {k: v for k, v in exc.headers.items() if k in ("Allow", "Retry-After")})
    except (ConnectionResetError, asyncio.CancelledError):
        raise
    except Exception as exc:  # noqa: BLE001 - a bug answers 500 in one line, the service goes on
        print(f"vdock serve: {request.method} {request.path}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return _error(500, "internal error")


@web.middleware
async def _guard(request: web.Request, handler):
    guard = request.app[GUARD]
    why = guard.foreign(request.scheme, request.host, request.url.host, request.headers)
    if why:
        return _error(403, why)
    if guard.authorized(request.headers, request.cookies):
        if request.path.startswith("/api/"):
            request.app[SERVICE].touch()  # a client is there: the deadman's poll
        return await handler(request)
    if request.path == "/api/session":  # checks the token itself
        return await handler(request)
    hdr = {"WWW-Authenticate": 'Bearer realm="vdock"'}
    if request.path == "/" and request.method == "GET":
        page, ctype = request.app[STATIC]["login.html"]
        return web.Response(body=page, status=401, content_type=ctype,
                            headers={**hdr, "Content-Security-Policy": _login_csp(page)})
    return _error(401, "a token is required (Authorization: Bearer TOKEN, or log in at /)", hdr)


async def _headers(request: web.Request, response: web.StreamResponse) -> None:
    response.headers.setdefault("Cache-Control", "no-store")
    response.headers["X-Content-Type-Options"] = "nosniff"
    response.headers.setdefault("Content-Security-Policy", _CSP)
    response.headers["Referrer-Policy"] = "no-referrer"


# --------------------------------------------------------------------------- bodies
async def _body(request: web.Request, known: tuple[str, ...]) -> dict:
    """The request's JSON object (empty body: {}); 400 naming what is wrong, 413 when too big."""
    raw = await request.read()
    if not raw.strip():
        return {}
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise Refused(400, f"body: not JSON ({getattr(exc, 'msg', type(exc).__name__)})") from None
    if not isinstance(data, dict):
        raise Refused(400, f"body: expected a JSON object, got {type(data).__name__}")
    for k in data:
        if k not in known:
            raise Refused(400, f"body: unknown key {str(k)[:40]!r} (known: {', '.join(known) or 'none'})")
    return data


async def _client(request: web.Request) -> str:
    client = (await _body(request, ("client",))).get("client", "api")
    if not isinstance(client, str) or not client or len(client) > 64 or not client.isprintable():
        raise Refused(400, "body.client: expected a printable string of 1-64 characters")
    return client


# --------------------------------------------------------------------------- handlers
async def _static(request: web.Request) -> web.Response:
    name = request.match_info.get("name", "index.html")
    files = request.app[STATIC]
    if name not in files or name == "login.html":
        raise web.HTTPNotFound(text=f"no such file: {name[:60]}")
    body, ctype = files[name]
    return web.Response(body=body, content_type=ctype)


async def _status(request: web.Request) -> web.Response:
    return web.Response(body=status_bytes(request.app[SERVICE].status()), content_type="application/json")


async def _openapi(request: web.Request) -> web.Response:
    return web.json_response(schema())


def _motion(kind: str, limited: bool = True):
    async def handler(request: web.Request) -> web.Response:
        client = await _client(request)
        if limited and not request.app[LIMITER].take():
            raise web.HTTPTooManyRequests(text="too many motion requests (serve.motion_rate_per_s)",
                                          headers={"Retry-After": "1"})
        getattr(request.app[SERVICE], kind)(client)
        return web.json_response({"accepted": kind}, status=202 if limited else 200)
    return handler


async def _session(request: web.Request) -> web.Response:
    guard = request.app[GUARD]
    token = (await _body(request, ("token",))).get("token")
    if guard.token is None:
        raise Refused(400, "no token is configured: nothing to log in to")
    sid = guard.login(token)
    if sid is None:
        raise Refused(401, "wrong token")
    resp = web.Response(status=204)
    resp.set_cookie(SESSION_COOKIE, sid, httponly=True, samesite="Strict", path="/")
    return resp


async def _status_stream(request: web.Request) -> web.StreamResponse:
    hub = request.app[HUB]
    with hub.client():
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "X-Accel-Buffering": "no"})
        await resp.prepare(request)
        last = -1
        try:
            while not hub.closed:
                seq, text = hub.status_text()
                if seq != last:
                    await resp.write(b"data: " + text + b"\n\n")
                    last = seq
                else:  # no cycle for a second: say so (the loop is reported not alive)
                    await resp.write(b"data: " + hub.status_text_now() + b"\n\n")
                await hub.next_cycle(last)
        except ConnectionResetError:
            pass
        return resp


async def _camera_mjpg(request: web.Request) -> web.StreamResponse:
    hub = request.app[HUB]
    with hub.client():
        resp = web.StreamResponse(headers={"Content-Type": "multipart/x-mixed-replace; boundary=frame"})
        await resp.prepare(request)
        last = -1
        try:
            while not hub.closed:
                seq, jpg = await hub.jpeg()
                if jpg is not None and seq != last:
                    await resp.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n%s\r\n"
                                     % (len(jpg), jpg))
                    last = seq
                await hub.next_cycle(last if jpg is not None else seq)
        except ConnectionResetError:
            pass
        return resp


async def _camera_jpg(request: web.Request) -> web.Response:
    _, jpg = await request.app[HUB].jpeg()
    if jpg is None:
        raise Refused(503, "no camera frame yet")
    return web.Response(body=jpg, content_type="image/jpeg")


# --------------------------------------------------------------------------- the app
def make_app(service: DockingService, token: Optional[str]) -> web.Application:
    sv = service.cfg.serve
    app = web.Application(middlewares=[_json_errors, _guard], client_max_size=MAX_BODY_BYTES)
    app[SERVICE] = service
    app[GUARD] = Guard(token)
    app[LIMITER] = RateLimiter(sv.motion_rate_per_s, sv.motion_burst)
    app[HUB] = Hub(service, sv.max_stream_clients)
    app[STATIC] = _static_files()
    app.on_response_prepare.append(_headers)

    async def start_hub(app: web.Application) -> None:
        await app[HUB].start()

    async def close_hub(app: web.Application) -> None:
        await app[HUB].close()

    app.on_startup.append(start_hub)
    app.on_shutdown.append(close_hub)
    r = app.router
    r.add_get("/", _static)
    r.add_get("/static/{name}", _static)
    r.add_get("/api/openapi.json", _openapi)
    r.add_get("/api/status", _status)
    r.add_get("/api/status/stream", _status_stream)
    r.add_get("/api/camera.mjpg", _camera_mjpg)
    r.add_get("/api/camera.jpg", _camera_jpg)
    for kind in ("dock", "undock", "cancel"):
        r.add_post(f"/api/{kind}", _motion(kind))
    r.add_post("/api/stop", _motion("stop", limited=False))
    r.add_post("/api/session", _session)
    return app


class ServerThread:
    """Serves ``app`` on ``host:port`` from its own thread and event loop."""

    def __init__(self, app: web.Application, host: str, port: int):
        self.app, self.host, self.port = app, host, port
        self._ready = threading.Event()
        self._error: Optional[BaseException] = None
        self._aio: Optional[asyncio.AbstractEventLoop] = None
        self._stop: Optional[asyncio.Event] = None
        self.thread = threading.Thread(target=self._run, name="vdock-http", daemon=True)

    def start(self) -> int:
        """Bind and serve; the port bound (``port`` 0: a free one).  OSError when it cannot bind."""
        self.thread.start()
        self._ready.wait()
        if self._error is not None:
            raise self._error
        return self.port

    def _run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._aio, self._stop = asyncio.get_running_loop(), asyncio.Event()
        runner = web.AppRunner(self.app, access_log=None, shutdown_timeout=1.0)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port)
            await site.start()
            self.port = site._server.sockets[0].getsockname()[1]
        except OSError as exc:
            self._error = exc
            self._ready.set()
            await runner.cleanup()
            return
        self._ready.set()
        await self._stop.wait()
        await runner.cleanup()

    def stop(self) -> None:
        if self._aio is not None and self._stop is not None and self.thread.is_alive():
            self._aio.call_soon_threadsafe(self._stop.set)
        self.thread.join(timeout=5.0)
