"""Who may drive the studio: only the page this server served, opened from the link it printed.

viser's websocket accepts any connection, so any web page open in the user's browser could connect to
ws://127.0.0.1:PORT and drive the studio. Two checks close that, as Jupyter does:

- A random token per run. The printed URL carries it (`/?token=...`); that first request answers with a
  cookie (HttpOnly, SameSite=Strict, named after the port, since cookies ignore ports) and a redirect to
  the same page without the token, so it does not stay in the address bar. Every later request, the
  websocket handshake included, must carry the cookie. Another site's page cannot read or send it.
- The handshake's Origin must be the server's own: the scheme and host:port the request was sent to (its
  Host header). A page on another site sends its own Origin and is refused before the token is looked at.
  A DNS-rebinding page (evil.example resolving to 127.0.0.1) is same-origin by this test but has no cookie;
  on a loopback-only server its Host is also not a loopback name, which is refused too.

`--host 0.0.0.0` keeps both checks. The wrapping is done on the one hook viser exposes to websockets,
`process_request`, while the server starts (`guarded_startup`): viser 1.1.1 is pinned, and this is
the only place that depends on how it calls `websockets.asyncio.server.serve`.
"""

from __future__ import annotations

import contextlib
import http
import http.cookies
import secrets
import threading
import urllib.parse
from collections.abc import Callable, Iterator
from typing import Any

LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1", "[::1]"})
TOKEN_PARAMETER = "token"
REFUSED_PAGE = (
    "This prism_loc studio only opens from the link it printed when it started "
    "(http://HOST:PORT/?token=...). Copy that link from the terminal."
)

# Sent with every page and refusal: no framing by another site (clickjacking); CSP frame-ancestors for today's
# browsers, X-Frame-Options for older ones.
FRAME_HEADERS = {"X-Frame-Options": "DENY", "Content-Security-Policy": "frame-ancestors 'none'"}

_startup_lock = threading.Lock()  # guarded_startup patches a module attribute: one server start at a time


def _host_name(host_header: str) -> str:
    """'127.0.0.1:8080' -> '127.0.0.1', '[::1]:8080' -> '[::1]', 'localhost' -> 'localhost'."""
    host = host_header.strip().lower()
    if host.startswith("["):
        return host[: host.find("]") + 1] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


class ConnectionGuard:
    """The token and the rules; `check(headers, path)` says whether a request may proceed.

    `loopback_only`: the server listens on a loopback address, so a Host header naming anything else comes
    from DNS rebinding and is refused.
    """

    def __init__(self, port: int, loopback_only: bool, token: str | None = None) -> None:
        self.token = token or secrets.token_urlsafe(24)
        self.port = int(port)
        self.loopback_only = loopback_only
        self.refused = 0  # requests refused so far (tests and the log read it)

    @property
    def cookie_name(self) -> str:
        return f"prism_loc_token_{self.port}"

    def url(self, host: str) -> str:
        """The link to print: the page with the token."""
        host = f"[{host}]" if ":" in host and not host.startswith("[") else host
        return f"http://{host}:{self.port}/?{TOKEN_PARAMETER}={self.token}"

    def _cookie_ok(self, cookie_headers: list[str]) -> bool:
        for header in cookie_headers:
            try:
                cookies = http.cookies.SimpleCookie(header)
            except http.cookies.CookieError:
                continue
            morsel = cookies.get(self.cookie_name)
            if morsel is not None and secrets.compare_digest(morsel.value.encode(), self.token.encode()):
                return True
        return False

    def _host_ok(self, host_header: str | None) -> bool:
        if not host_header:
            return False
        return not self.loopback_only or _host_name(host_header) in LOOPBACK_HOSTS

    @staticmethod
    def _single(headers: Any, name: str) -> str | None:
        """A header that must appear once; two Host or Origin headers are refused, never guessed between."""
        values = headers.get_all(name)
        return values[0] if len(values) == 1 else None

    def check_websocket(self, headers: Any) -> str | None:
        """None if the handshake may proceed, else why it is refused (one line)."""
        host = self._single(headers, "Host")
        if not self._host_ok(host):
            return f"Host {host!r} is not this server's"
        origin = self._single(headers, "Origin")
        if not origin:
            return "no Origin header: only the studio's own page may connect"
        parsed = urllib.parse.urlsplit(origin)
        if parsed.scheme not in ("http", "https") or parsed.netloc.lower() != host.strip().lower():
            return f"Origin {origin!r} is not this server's ({host})"
        if not self._cookie_ok(headers.get_all("Cookie")):
            return "no valid studio token: open the link the studio printed"
        return None

    def check_page(self, headers: Any, path: str) -> tuple[str, str | None]:
        """('serve' | 'redirect' | 'refuse', the redirect location or the refusal reason)."""
        host = self._single(headers, "Host")
        if not self._host_ok(host):
            return "refuse", f"Host {host!r} is not this server's"
        parts = urllib.parse.urlsplit(path)
        query = urllib.parse.parse_qsl(parts.query, keep_blank_values=True)
        given = [value for key, value in query if key == TOKEN_PARAMETER]
        if given:
            if not secrets.compare_digest(given[0].encode(), self.token.encode()):
                return "refuse", "wrong studio token"
            # Always to "/" (with the other query parameters): a path from the request ("/\\evil.example.com",
            # "//evil.example.com") is read by browsers as another host, an open redirect off this server.
            rest = urllib.parse.urlencode([(k, v) for k, v in query if k != TOKEN_PARAMETER])
            return "redirect", "/" + (f"?{rest}" if rest else "")
        if self._cookie_ok(headers.get_all("Cookie")):
            return "serve", None
        return "refuse", "no studio token"

    def set_cookie_header(self) -> str:
        return f"{self.cookie_name}={self.token}; Path=/; HttpOnly; SameSite=Strict"

    def wrap(self, process_request: Callable | None) -> Callable:
        """viser's `process_request` (serves its client files) behind the checks above."""
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        def framed(response: Response) -> Response:
            # No other site may show the studio in a frame and trick the user into clicking its controls.
            for name, value in FRAME_HEADERS.items():
                if name in response.headers:
                    del response.headers[name]
                response.headers[name] = value
            return response

        def refuse(connection: Any, reason: str) -> Response:
            self.refused += 1
            connection.logger.info("prism_loc: refused %s", reason)
            return connection.respond(http.HTTPStatus.FORBIDDEN, f"{REFUSED_PAGE}\n({reason})\n")

        def guarded(connection: Any, request: Any) -> Response | None:
            if request.headers.get("Upgrade", "").lower() == "websocket":
                reason = self.check_websocket(request.headers)
                return None if reason is None else refuse(connection, reason)
            verdict, detail = self.check_page(request.headers, request.path)
            if verdict == "refuse":
                return framed(refuse(connection, detail or ""))
            if verdict == "redirect":
                headers = Headers(
                    {"Location": detail or "/", "Set-Cookie": self.set_cookie_header(), "Content-Length": "0"}
                )
                return framed(Response(http.HTTPStatus.SEE_OTHER, "See Other", headers, b""))
            response = process_request(connection, request) if process_request is not None else None
            return None if response is None else framed(response)

        return guarded


@contextlib.contextmanager
def guarded_startup(
    guard_for_port: Callable[[int], ConnectionGuard], max_message_bytes: int = 1 << 20
) -> Iterator[list[ConnectionGuard]]:
    """Within this block, the websocket server viser starts gets its `process_request` wrapped.

    viser binds the asked port or the next free one, so the guard is made per port tried
    (`guard_for_port(port)`); the list yielded holds them, the last is the bound server's. A websocket message
    larger than `max_message_bytes` closes its connection.
    viser's constructor returns only once its server is listening, so restoring `serve` on exit is safe.
    """
    import websockets.asyncio.server as ws_server

    guards: list[ConnectionGuard] = []
    original = ws_server.serve

    def serve(handler: Any, host: Any, port: int, *args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        guard = guard_for_port(port)
        guards.append(guard)
        kwargs["max_size"] = max_message_bytes  # viser asks for 50 MiB a message (client_limits.py)
        return original(handler, host, port, *args, process_request=guard.wrap(process_request), **kwargs)

    with _startup_lock:
        ws_server.serve = serve
        try:
            yield guards
        finally:
            ws_server.serve = original
