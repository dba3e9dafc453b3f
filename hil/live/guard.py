"""Who may watch the live view and who may steer it (docs/live.md, "Security").

The Foxglove SDK's server takes a WebSocket from anyone who reaches its port: its handshake
checks only the subprotocol, and its listener learns a client's number, never its request
(no Origin, no Host, no query). So the live server puts a small check in front of it:
:class:`Front` listens on the public ``HOST:PORT``, reads each connection's HTTP request,
applies :class:`Policy` and then passes the connection on, byte for byte, to one of two SDK
servers listening on a random loopback address of this machine (127.x.y.z, with a free
port):

- a foreign ``Origin`` (a page of another site in the user's browser) or a foreign
  ``Host`` (DNS rebinding) gets ``403 Forbidden``, reaches neither server and is reported
  (``on_refused``: the bridge books it as the event ``live_refused``);
- a connection whose URL carries the run's token (``?token=...``, compared in constant
  time) goes to the *steering* server, which offers the parameters capability; the front
  then sends, as the first request of that connection, the token as the parameter
  :data:`TOKEN_PARAM`, so the steering server itself knows which of its clients may write
  (a client that reached it by another way writes nothing without the token);
- any other connection goes to the *watching* server, which offers no parameters: a
  change it is sent is refused by the SDK ("Server does not support parameters
  capability").

Allowed Origins: none at all (desktop apps, scripts), the page's own (``http://HOST:PORT+1``
under an allowed host), :data:`FOXGLOVE_APP` and those given with ``--live-allow-origin``.
Allowed Hosts, always with the port: the bound address, ``localhost``, ``127.0.0.1`` and
``[::1]``; when bound to all addresses (``0.0.0.0``, ``::``) also any IP address and this
machine's own name. Bound beyond loopback, the live view steers only with ``--live-write``.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import os
import socket
import threading
from urllib.parse import parse_qs, urlsplit

FOXGLOVE_APP = "https://app.foxglove.dev"     # the Foxglove web app's origin
TOKEN_PARAM = "hil.token"                     # the front's first request on a steering connection
TOKEN_ENV = "HIL_LIVE_TOKEN"                  # how the run hands the live server its token
HEAD_LIMIT = 16 << 10                         # bytes of a request line and headers at most
HEAD_TIMEOUT_S = 10.0
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")


def is_loopback(host: str) -> bool:
    """``host`` names this machine only (localhost, 127.0.0.0/8, ::1)."""
    h = str(host).strip("[]").lower()
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def is_wildcard(host: str) -> bool:
    return str(host).strip("[]") in ("0.0.0.0", "::", "")


def internal_address() -> str:
    """A random loopback address for the SDK's own servers (Linux routes all of 127/8 to
    the loopback device); 127.0.0.1 where another one cannot be bound."""
    addr = "127.{}.{}.{}".format(*os.urandom(3))
    addr = addr if not addr.endswith((".0", ".255")) else "127.0.0.1"
    try:
        with socket.socket() as s:
            s.bind((addr, 0))
    except OSError:
        return "127.0.0.1"
    return addr


def check_origin_text(origin: str) -> str:
    """``--live-allow-origin``: ``SCHEME://HOST[:PORT]``, as a browser sends it; ValueError."""
    u = urlsplit(origin)
    if u.scheme not in ("http", "https") or not u.hostname or u.path not in ("", "/") \
            or u.query or u.fragment or u.username:
        raise ValueError(f"{origin!r}: expected an origin, SCHEME://HOST[:PORT] (e.g. {FOXGLOVE_APP})")
    return origin.rstrip("/").lower()


def _split_host(value: str) -> tuple[str, int | None]:
    """A Host header's name and port (``[::1]:8765``, ``bench:8765``, ``bench``)."""
    v = value.strip().lower()
    if v.startswith("["):
        name, _, rest = v[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ""
    else:
        name, sep, port = v.rpartition(":")
        if not sep:
            name, port = v, ""
    name = name.rstrip(".")
    return name, (int(port) if port.isdigit() else None)


class Policy:
    """The checks of the front and of the page's HTTP server; ``ws_port`` and ``http_port``
    are set once both listen. ``token``: the run's secret (None: nobody steers); ``write``:
    steering allowed beyond loopback (``--live-write``)."""

    def __init__(self, host: str, token: str | None, write: bool = False,
                 allow_origins=()):
        self.host = str(host).strip("[]").lower()
        self.token = token or None
        self.steering = self.token is not None and (is_loopback(self.host) or bool(write))
        self.origins = {FOXGLOVE_APP, *(check_origin_text(o) for o in allow_origins)}
        self.ws_port: int | None = None
        self.http_port: int | None = None
        names = {self.host, *LOOPBACK_NAMES}
        if is_wildcard(self.host):
            names |= {socket.gethostname().lower(), socket.getfqdn().lower()}
        self.names = names

    def host_ok(self, name: str, port: int | None, want_port: int | None) -> bool:
        if port is None or port != want_port:
            return False
        if name in self.names:
            return True
        if is_wildcard(self.host):                 # any address of this machine, no names
            try:
                ipaddress.ip_address(name)
                return True
            except ValueError:
                return False
        return False

    def origin_ok(self, origin: str | None) -> bool:
        if origin is None:
            return True                            # not a browser: desktop apps, scripts
        o = origin.strip().rstrip("/").lower()
        if o in self.origins:
            return True
        u = urlsplit(o)
        if u.scheme != "http" or not u.hostname:
            return False
        # the page's own origin: http://HOST:PORT+1 under a host this server answers to
        return self.host_ok(*_split_host(u.netloc), self.http_port)

    def refusal(self, headers: dict, port: int | None) -> str | None:
        """Why a request with ``headers`` (lower-case names, a list of values each) to
        ``port`` is refused, or None."""
        hosts = headers.get("host", [])
        if len(hosts) != 1:
            return f"{'no' if not hosts else 'more than one'} Host header"
        if not self.host_ok(*_split_host(hosts[0]), port):
            return f"foreign Host {hosts[0]!r}"
        origins = headers.get("origin", [])
        if len(origins) > 1:
            return "more than one Origin header"
        if not self.origin_ok(origins[0] if origins else None):
            return f"foreign Origin {origins[0]!r}"
        return None

    def token_ok(self, token) -> bool:
        """``token`` is the run's, compared in constant time; False when nobody steers."""
        if not self.steering or not isinstance(token, str):
            return False
        return hmac.compare_digest(token.encode(), self.token.encode())


def parse_head(head: bytes) -> tuple[str, str, str, dict]:
    """``(method, target, version, {name: [values]})`` of a request's head; ValueError."""
    lines = head.decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3:
        raise ValueError("not an HTTP request line")
    headers: dict[str, list[str]] = {}
    for line in lines[1:]:
        if not line:
            continue
        name, sep, value = line.partition(":")
        if not sep:
            raise ValueError("a header without ':'")
        headers.setdefault(name.strip().lower(), []).append(value.strip())
    return parts[0], parts[1], parts[2], headers


def forbidden(reason: str) -> bytes:
    body = f"403 Forbidden: {reason}\n".encode()
    return (b"HTTP/1.1 403 Forbidden\r\nContent-Type: text/plain; charset=utf-8\r\n"
            b"Content-Length: " + str(len(body)).encode() + b"\r\nConnection: close\r\n\r\n" + body)


def client_text_frame(text: str) -> bytes:
    """One masked WebSocket text frame (RFC 6455 5.2; a client's frames are masked)."""
    data = text.encode()
    n = len(data)
    head = bytearray([0x81])
    if n < 126:
        head.append(0x80 | n)
    elif n < 1 << 16:
        head += bytes([0x80 | 126]) + n.to_bytes(2, "big")
    else:
        head += bytes([0x80 | 127]) + n.to_bytes(8, "big")
    key = os.urandom(4)
    return bytes(head) + key + bytes(b ^ key[i % 4] for i, b in enumerate(data))


class Front:
    """The public WebSocket port: each connection checked (:class:`Policy`), then passed
    to the steering or the watching SDK server (``(host, port)`` each; ``steer`` None when
    nobody steers). ``on_refused(dict)`` is called for each refused connection. Its asyncio
    loop runs in a daemon thread; the socket is bound in :meth:`__init__` (an address in use
    is an OSError there)."""

    def __init__(self, policy: Policy, host: str, port: int, watch: tuple[str, int],
                 steer: tuple[str, int] | None, on_refused=lambda info: None):
        self.policy = policy
        self.watch, self.steer = watch, steer
        self.on_refused = on_refused
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.sock = socket.create_server((host, port), family=family)
        self.port = self.sock.getsockname()[1]
        self.connections = 0
        self.refused = 0
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._run, name="live-front", daemon=True)

    def start(self) -> "Front":
        self._thread.start()
        return self

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.loop.run_until_complete(self._serve())

    async def _serve(self) -> None:
        self._server = await asyncio.start_server(self._handle, sock=self.sock, limit=HEAD_LIMIT)
        async with self._server:
            await self._server.serve_forever()

    def stop(self) -> None:
        def _close():
            self._server.close()
        try:
            self.loop.call_soon_threadsafe(_close)
        except RuntimeError:
            pass

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        peer = f"{peer[0]}:{peer[1]}" if isinstance(peer, tuple) else str(peer)
        b_writer = None
        try:
            try:
                head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
                method, target, version, headers = parse_head(head)
            except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, asyncio.TimeoutError,
                    ValueError, ConnectionError):
                return
            why = self.policy.refusal(headers, self.policy.ws_port)
            if why is not None:
                self.refused += 1
                writer.write(forbidden(why))
                await writer.drain()
                self.on_refused({"server": "websocket", "peer": peer, "error": why,
                                 "origin": (headers.get("origin") or [None])[0],
                                 "host_header": (headers.get("host") or [None])[0]})
                return
            self.connections += 1
            token = (parse_qs(urlsplit(target).query).get("token") or [None])[0]
            steer = self.steer is not None and self.policy.token_ok(token)
            if token is not None and not steer:
                self.on_refused({"server": "websocket", "peer": peer,
                                 "error": "a token that is not the run's (or steering is "
                                          "off): connected read-only"})
            b_reader, b_writer = await asyncio.open_connection(*(self.steer if steer else self.watch))
            # the request as it came, without its query (the token stays here)
            b_writer.write(f"{method} {urlsplit(target).path or '/'} {version}\r\n".encode()
                           + head.split(b"\r\n", 1)[1])
            resp = await b_reader.readuntil(b"\r\n\r\n")
            writer.write(resp)
            if steer and resp.startswith(b"HTTP/1.1 101"):
                b_writer.write(client_text_frame(
                    '{"op":"setParameters","parameters":[{"name":"%s","value":"%s"}]}'
                    % (TOKEN_PARAM, token)))
            await asyncio.gather(_pipe(reader, b_writer), _pipe(b_reader, writer))
        except (ConnectionError, OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError):
            pass
        finally:
            for w in (writer, b_writer):
                if w is not None:
                    try:
                        w.close()
                    except (ConnectionError, OSError, RuntimeError):
                        pass


async def _pipe(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
    try:
        while True:
            data = await r.read(1 << 16)
            if not data:
                break
            w.write(data)
            await w.drain()
    except (ConnectionError, OSError):
        pass
    finally:
        try:
            w.close()
        except (ConnectionError, OSError, RuntimeError):
            pass
