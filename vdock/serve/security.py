"""Who may talk to ``vdock serve``, from where and how often.

- It binds 127.0.0.1 by default; an address that is not loopback needs a token
  (``serve.token`` or the environment's ``VDOCK_SERVE_TOKEN``, 16 characters at least).
- With a token, every request needs it, the camera stream and the console's files
  included: ``Authorization: Bearer TOKEN``, or the session cookie (HttpOnly,
  SameSite=Strict) that the console's login gets from ``POST /api/session``.
- No CORS headers are ever sent.  A request that a browser marks as coming from
  another site (``Origin``, ``Sec-Fetch-Site``) is refused with 403, and without a
  token the ``Host`` must be a loopback name, so a web page cannot drive the robot
  through the browser of someone sitting at it (nor by DNS rebinding).
- Dock, undock and cancel share one token bucket; stop is never limited.
"""

from __future__ import annotations

import hmac
import ipaddress
import os
import secrets
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Mapping, Optional

from vdock.errors import InputError

TOKEN_ENV = "VDOCK_SERVE_TOKEN"
MIN_TOKEN_CHARS = 16
SESSION_COOKIE = "vdock_session"
_LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1"}


@dataclass(frozen=True)
class Bind:
    host: str
    port: int

    @property
    def loopback(self) -> bool:
        if self.host == "localhost":
            return True
        return ipaddress.ip_address(self.host).is_loopback

    def url(self, port: Optional[int] = None) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port if port is None else port}/"


def parse_bind(text: str, what: str = "bind") -> Bind:
    """``HOST:PORT`` (``[::1]:8080`` for IPv6); HOST an IP address or localhost, PORT 0-65535 (0: any free).
    ``what`` names where it came from in the error (``--bind``, ``serve.bind``)."""
    host, sep, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not (port.isascii() and port.isdigit()) or int(port) > 65535:  # (not "²")
        raise InputError(f"{what} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise InputError(f"{what} {text!r}: HOST must be an IP address or localhost") from None
    return Bind(host, int(port))


def resolve_token(config_token: Optional[str], bind: Bind, env: Mapping[str, str] = os.environ) -> Optional[str]:
    """The token in force (the environment's wins), checked: required off loopback, long enough."""
    token = env.get(TOKEN_ENV) or config_token
    if token is not None and len(token) < MIN_TOKEN_CHARS:
        raise InputError(f"serve.token / {TOKEN_ENV}: at least {MIN_TOKEN_CHARS} characters, got {len(token)}")
    if token is None and not bind.loopback:
        raise InputError(f"bind {bind.host}: an address other than loopback needs a token "
                         f"(serve.token or {TOKEN_ENV})")
    return token


class RateLimiter:
    """A token bucket: ``burst`` requests at once, refilled at ``rate_per_s``."""

    def __init__(self, rate_per_s: float, burst: int):
        self.rate, self.burst = rate_per_s, float(burst)
        self.tokens, self.t = float(burst), time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class Guard:
    """Decides, per request, 403 (another site), 401 (no token) or go."""

    def __init__(self, token: Optional[str], max_sessions: int = 64):
        self.token = token
        self._sessions: OrderedDict[str, None] = OrderedDict()
        self._max_sessions = max_sessions

    def foreign(self, scheme: str, host_header: str, host_name: Optional[str], headers: Mapping[str, str]) -> str:
        """Why a request looks sent by another site's page ("" when it does not)."""
        if headers.get("Sec-Fetch-Site", "") in ("cross-site", "same-site"):
            return "cross-site request refused"
        origin = headers.get("Origin")
        if origin is not None and origin != f"{scheme}://{host_header}":
            return f"request from origin {origin[:80]!r} refused"
        if self.token is None and (host_name or "") not in _LOOPBACK_NAMES:
            return f"Host {str(host_name)[:80]!r} refused: without a token only loopback names are served"
        return ""

    def authorized(self, headers: Mapping[str, str], cookies: Mapping[str, str]) -> bool:
        if self.token is None:
            return True
        auth = headers.get("Authorization", "")
        if auth.startswith("Bearer ") and hmac.compare_digest(auth[7:].strip().encode(), self.token.encode()):
            return True
        sid = cookies.get(SESSION_COOKIE, "")
        return any(hmac.compare_digest(sid.encode(), s.encode()) for s in self._sessions)

    def login(self, token: object) -> Optional[str]:
        """A new session id for the right token, else None."""
        if self.token is None or not isinstance(token, str) \
                or not hmac.compare_digest(token.encode(), self.token.encode()):
            return None
        sid = secrets.token_urlsafe(24)
        self._sessions[sid] = None
        while len(self._sessions) > self._max_sessions:
            self._sessions.popitem(last=False)
        return sid
