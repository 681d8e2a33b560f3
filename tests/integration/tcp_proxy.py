"""A TCP proxy on loopback that a test can cut and heal: one network link, under its control.

``TcpProxy(target_port)`` accepts on 127.0.0.1 (a free port, :attr:`TcpProxy.port`) and
forwards every connection to ``127.0.0.1:target_port``, both ways, one thread per direction.
:meth:`TcpProxy.cut` closes every forwarded connection and, until :meth:`TcpProxy.heal`,
closes each new one as soon as it is accepted (the listening port stays bound, so the peer
sees its connections refused, as behind a dead link, and nobody else can take the port).
"""

from __future__ import annotations

import socket
import threading
import time

BUFFER_BYTES = 65536


class TcpProxy:
    """Forward 127.0.0.1:<port> to 127.0.0.1:``target_port`` until cut; a context manager.

    Parameters
    ----------
    target_port : int
        Port on 127.0.0.1 every accepted connection is forwarded to.

    Attributes
    ----------
    port : int
        Where the proxy accepts.
    forwarded_at : list of float
        Unix time of each connection accepted and forwarded (not of refused ones).
    refused : int
        Connections accepted while cut and closed at once.
    """

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port: int = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        self._open: set[socket.socket] = set()
        self._cut = False
        self._closed = threading.Event()
        self.forwarded_at: list[float] = []
        self.refused = 0
        self._acceptor = threading.Thread(target=self._accept_loop, name="tcp-proxy-accept",
                                          daemon=True)
        self._acceptor.start()

    # -- control ---------------------------------------------------------------------------
    def cut(self) -> None:
        """Close every forwarded connection and refuse new ones until :meth:`heal`."""
        with self._lock:
            self._cut = True
            doomed = list(self._open)
            self._open.clear()
        for s in doomed:
            _close(s)

    def heal(self) -> None:
        """Forward new connections again (closed ones stay closed: the peer reconnects)."""
        with self._lock:
            self._cut = False

    @property
    def is_cut(self) -> bool:
        with self._lock:
            return self._cut

    def open_connections(self) -> int:
        """Sockets (both ends of each forwarded connection) currently open."""
        with self._lock:
            return len(self._open)

    def close(self) -> None:
        """Stop accepting, close everything and wait for the acceptor thread."""
        self._closed.set()
        self.cut()
        _close(self._listener)
        self._acceptor.join(timeout=5)

    def __enter__(self) -> TcpProxy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- threads ---------------------------------------------------------------------------
    def _accept_loop(self) -> None:
        self._listener.settimeout(0.1)  # to notice close() without a connection arriving
        while not self._closed.is_set():
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:  # listener closed
                return
            client.settimeout(None)
            if self.is_cut:
                self.refused += 1
                _close(client)
                continue
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port), timeout=2)
            except OSError:
                _close(client)
                continue
            upstream.settimeout(None)
            with self._lock:
                if self._cut:  # cut while connecting
                    self.refused += 1
                    _close(client)
                    _close(upstream)
                    continue
                self._open.update((client, upstream))
                self.forwarded_at.append(time.time())
            for src, dst in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(src, dst), name="tcp-proxy-pump",
                                 daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        """Copy ``src`` to ``dst`` until either end closes; then close both."""
        try:
            while True:
                data = src.recv(BUFFER_BYTES)
                if not data:
                    break
                dst.sendall(data)
        except OSError:
            pass
        with self._lock:
            self._open.discard(src)
            self._open.discard(dst)
        _close(src)
        _close(dst)


def _close(s: socket.socket) -> None:
    """Shut down and close ``s`` (the other end sees EOF at once), ignoring errors."""
    try:
        s.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    try:
        s.close()
    except OSError:
        pass
