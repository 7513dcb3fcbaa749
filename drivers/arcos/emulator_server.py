"""Real-time transports for the ARCOS emulator: a pseudo-terminal and a one-client TCP server.

Each runs the pure ArcosEmulator on a thread with time.monotonic, waking at the emulator's own
deadlines (SIP slots are absolute, so wake-up jitter never accumulates).
"""

from __future__ import annotations

import abc
import errno
import os
import select
import socket
import threading
import time
import traceback
import tty
from types import TracebackType
from typing import Any, Self

from adacov.drivers.arcos.emulator_core import ArcosEmulator
from adacov.drivers.arcos.emulator_world import SharedPoses

_MAX_WAIT_S = 0.05  # the thread checks for stop() at least this often
_NO_CLIENT_POLL_S = 0.02


class _Transport(abc.ABC):
    """Thread, lock and pump loop shared by PtyServer and TcpServer."""

    def __init__(self, emulator: ArcosEmulator | None, emulator_kwargs: dict[str, Any]) -> None:
        self.emulator = emulator or ArcosEmulator(clock=time.monotonic, **emulator_kwargs)
        self.lock = threading.Lock()  # hold it to touch the emulator while the thread runs
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.bytes_in = self.bytes_out = self.bytes_discarded = 0
        self._drop_requested = False
        self.errors = 0  # exceptions the pump thread survived
        self.shared: SharedPoses | None = None  # other emulators' poses (emulator_world.py)

    # -- life cycle -------------------------------------------------------------------------

    def start(self) -> Self:
        if self._thread is None:
            self._open()
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._close()
        if self.shared is not None:
            self.shared.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    # -- fault injection ---------------------------------------------------------------------

    @property
    def silent(self) -> bool:
        return self.emulator.silent

    @silent.setter
    def silent(self, value: bool) -> None:
        with self.lock:
            self.emulator.silent = value

    def drop_connection(self) -> None:
        """Cut the link: the session ends and the client must handshake again."""
        with self.lock:
            self.emulator.reset()
            self._drop_requested = True  # the pump thread closes the socket it may be using

    # -- the pump ------------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._pump_once()
            except Exception:  # a bench tool keeps serving; the traceback says what went wrong
                self.errors += 1
                traceback.print_exc()
                self._stop.wait(0.1)

    def _pump_once(self) -> None:
        if self._drop_requested:
            self._drop_requested = False
            self._disconnect()
        with self.lock:
            deadline = self.emulator.next_deadline()
        wait = _MAX_WAIT_S if deadline is None else deadline - time.monotonic()
        data = self._poll(min(max(wait, 0.0), _MAX_WAIT_S))
        with self.lock:
            out = self.emulator.receive(data) if data else []
            out += self.emulator.step()
            emu = self.emulator
            if self.shared is not None and emu.world is not None:
                self.shared.sync(emu.world, emu.world_pose)
        if out:
            self._send(b"".join(out))

    @abc.abstractmethod
    def _poll(self, timeout_s: float) -> bytes:
        """Wait up to ``timeout_s`` for client bytes; b"" when none came."""

    @abc.abstractmethod
    def _send(self, data: bytes) -> None:
        """Write to the client, or discard (and count) when none is there."""

    @abc.abstractmethod
    def _open(self) -> None:
        """Create the pty or the listening socket."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the pty or the sockets."""

    @abc.abstractmethod
    def _disconnect(self) -> None:
        """Hang up on the current client, if the transport can."""


class PtyServer(_Transport):
    """The emulator on a pseudo-terminal; point a client at ``path`` (e.g. /dev/pts/5).

    Like a serial cable, a client that goes away does not end the session. While no client has
    the slave open (reads give EIO) outgoing bytes are discarded, as on an unplugged serial line.
    ``drop_connection()`` acts like a controller reset: the session ends, the next SIP never comes.
    """

    def __init__(self, emulator: ArcosEmulator | None = None, **emulator_kwargs: Any) -> None:
        super().__init__(emulator, emulator_kwargs)
        self._master: int | None = None
        self.path = ""
        self.client_attached = False

    def _open(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing, no CR/LF mapping: docs/arcos.md §1
        self.path = os.ttyname(slave)
        os.close(slave)  # the client opens it; the settings stay with the pty
        os.set_blocking(master, False)
        self._master = master

    def _close(self) -> None:
        if self._master is not None:
            os.close(self._master)
            self._master = None

    def _disconnect(self) -> None:
        return  # a pty cannot hang up on its client; closing the session is all we can do

    def _poll(self, timeout_s: float) -> bytes:
        assert self._master is not None
        if not self.client_attached:
            self._stop.wait(min(timeout_s, _NO_CLIENT_POLL_S))
        else:
            select.select([self._master], [], [], timeout_s)
        try:
            data = os.read(self._master, 4096)
        except BlockingIOError:
            self.client_attached = True
            return b""
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self.client_attached = False  # EIO: nobody has the slave open
            return b""
        self.client_attached = True
        self.bytes_in += len(data)
        return data

    def _send(self, data: bytes) -> None:
        if not self.client_attached or self._master is None:
            self.bytes_discarded += len(data)
            return
        try:
            sent = os.write(self._master, data)
        except (BlockingIOError, OSError):
            sent = 0  # the client stopped reading and the pty buffer is full: drop, like a UART
        self.bytes_out += sent
        self.bytes_discarded += len(data) - sent


class TcpServer(_Transport):
    """The emulator on TCP (MobileSim/AMRISim convention: port 8101), one client at a time.

    Clients connecting while one is served are closed at once. A client disconnecting ends the
    session (as AMRISim does); CLOSE keeps the socket open so a client may handshake again.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8101,
        emulator: ArcosEmulator | None = None,
        **emulator_kwargs: Any,
    ) -> None:
        super().__init__(emulator, emulator_kwargs)
        self.host, self.port = host, port
        self._listener: socket.socket | None = None
        self._client: socket.socket | None = None
        self.clients_served = self.clients_rejected = 0

    @property
    def url(self) -> str:
        """The pyserial URL of this server, e.g. ``socket://127.0.0.1:8101``."""
        return f"socket://{self.host}:{self.port}"

    def _open(self) -> None:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, self.port))
        except OSError:
            listener.close()
            raise
        listener.listen(1)
        listener.setblocking(False)
        self.port = listener.getsockname()[1]
        self._listener = listener

    def _close(self) -> None:
        self._disconnect()
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def _disconnect(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def _poll(self, timeout_s: float) -> bytes:
        assert self._listener is not None
        client = self._client
        watch = [self._listener] + ([client] if client is not None else [])
        readable, _, _ = select.select(watch, [], [], timeout_s)
        if self._listener in readable:
            self._accept()
        if client is None or client not in readable or client is not self._client:
            return b""
        try:
            data = client.recv(4096)
        except OSError:
            data = b""
        if not data:
            self._lost_client()
            return b""
        self.bytes_in += len(data)
        return data

    def _accept(self) -> None:
        assert self._listener is not None
        try:
            conn, _ = self._listener.accept()
        except OSError:
            return
        if self._client is not None:
            self.clients_rejected += 1  # counted first: the client may look as soon as it closes
            conn.close()
            return
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(1.0)
        self._client = conn
        self.clients_served += 1

    def _lost_client(self) -> None:
        with self.lock:
            self.emulator.reset()
            self._disconnect()

    def _send(self, data: bytes) -> None:
        client = self._client
        if client is None:
            self.bytes_discarded += len(data)
            return
        try:
            client.sendall(data)
            self.bytes_out += len(data)
        except OSError:
            self._lost_client()
