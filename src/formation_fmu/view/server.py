"""The view's server: the page over HTTP and its updates over a WebSocket, in threads.

One :func:`websockets.sync.server.serve` server (the ``websockets`` package, threaded; no
event loop in the runner's process) answers ``GET /`` and ``GET /view.js`` with the files
of ``static/`` (everything the page needs: no network) and ``/ws`` with the WebSocket.  Its
accept loop runs in one thread, each connection in its own: a connection thread sends the
viewer the whole history first (:meth:`feed.hello`), then whatever is new whenever there
is something (:meth:`feed.next_message`), so a slow viewer gets fewer, larger updates and
holds up nobody else.

The address is loopback unless asked otherwise: :func:`check_bind` refuses any other
unless ``allow_remote`` (``--view-remote``), as the robot link asks for ``--bind``.  On
loopback a request must name this server in its ``Host`` header and, from a browser, come
from a page of this server (``Origin``): another site open in the viewer's browser cannot
read the run through it (403).
"""
import threading
from importlib import resources

from ..errors import FormationError, InputError
from ..hil.netlink.protocol import is_loopback

#: The files of the page: path -> (file in static/, content type).
FILES = {"/": ("index.html", "text/html; charset=utf-8"),
         "/index.html": ("index.html", "text/html; charset=utf-8"),
         "/view.js": ("view.js", "text/javascript; charset=utf-8")}
#: [s] a connection thread waits for an update before it looks whether to end.
POLL = 0.5
#: [s] a closing connection waits for its viewer's answer (a stuck viewer is then cut off).
CLOSE_TIMEOUT = 1.0


class ViewError(FormationError, RuntimeError):
    """The view's server could not start (its port taken, ...): exit 1, one line."""


def check_bind(host, port, allow_remote=False):
    """Check the view's address: loopback unless *allow_remote*; a port 0 .. 65535.

    Raises
    ------
    formation_fmu.errors.InputError
        (exit 2) naming the address.

    Examples
    --------
    >>> check_bind("127.0.0.1", 0)
    >>> check_bind("0.0.0.0", 8765)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    formation_fmu.errors.InputError: --view-bind 0.0.0.0: not a loopback address; ...
    """
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InputError(f"--view {port!r}: a port 0 .. 65535 (0: any free port)")
    if not is_loopback(host) and not allow_remote:
        raise InputError(f"--view-bind {host}: not a loopback address; the view would be "
                         "reachable from other machines (say so with --view-remote)")


def page_file(name):
    """The bytes of ``static/<name>``."""
    return (resources.files(__package__) / "static" / name).read_bytes()


class ViewServer:
    """The page and its WebSocket for *feed*, on *host*:*port* (0: any free port).

    Parameters
    ----------
    feed : object
        ``hello() -> (text, at)`` and ``next_message(at, timeout) -> (text or None, at)``
        and ``closed`` (:class:`.live.Publisher`, :class:`.replay.Replay`).

    Attributes
    ----------
    url : str
        ``http://host:port/``.
    connections : int
        Viewers connected now.
    """

    def __init__(self, feed, host="127.0.0.1", port=0, remote=False):
        from websockets.sync.server import serve
        self.feed = feed
        self.connections = 0
        self.served = 0
        self._lock = threading.Lock()
        self._files = {path: (page_file(name), ctype) for path, (name, ctype) in FILES.items()}
        try:
            self.server = serve(self._handler, host, port, process_request=self._http,
                                compression=None, max_size=2 ** 16, ping_interval=None,
                                close_timeout=CLOSE_TIMEOUT)
        except OSError as exc:
            raise ViewError(f"--view: cannot serve on {host}:{port}: {exc.strerror or exc}") \
                from None
        self.host, self.port = self.server.socket.getsockname()[:2]
        self.url = f"http://{self.host}:{self.port}/"
        # loopback: only requests addressed to this server (no DNS rebinding) and pages
        # served by it (no other site's page reads the run through the viewer's browser)
        self.hosts = None if remote else {f"{h}:{self.port}" for h in
                                          (self.host, "127.0.0.1", "localhost", "[::1]")}
        self._thread = threading.Thread(target=self.server.serve_forever,
                                        name="formation-view-server", daemon=True)

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        """Close the listening socket and every connection, wait for their threads."""
        self.server.shutdown()
        self._thread.join(timeout=5.0)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _http(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response
        path = request.path.split("?", 1)[0]
        hosts, origins = request.headers.get_all("Host"), request.headers.get_all("Origin")
        if self.hosts is not None and (len(hosts) != 1 or hosts[0] not in self.hosts
                                       or len(origins) > 1 or any(
                                           o.removeprefix("http://") not in self.hosts
                                           for o in origins)):
            return connection.respond(403, "this view answers its own pages on loopback only\n")
        if path == "/ws":
            return None                      # the WebSocket handshake goes on
        if path not in self._files:
            return connection.respond(404, "not found\n")
        body, ctype = self._files[path]
        return Response(200, "OK", Headers([("Content-Type", ctype),
                                            ("Content-Length", str(len(body))),
                                            ("Cache-Control", "no-store")]), body)

    def _handler(self, connection):
        from websockets.exceptions import ConnectionClosed
        from websockets.protocol import State
        with self._lock:
            self.connections += 1
            self.served += 1
        try:
            text, at = self.feed.hello()
            connection.send(text)
            while True:
                text, at = self.feed.next_message(at, POLL)
                if text is not None:
                    connection.send(text)
                elif self.feed.closed or connection.protocol.state is not State.OPEN:
                    return                   # the feed ended, or the server closed it
        except ConnectionClosed:
            return
        finally:
            with self._lock:
                self.connections -= 1
