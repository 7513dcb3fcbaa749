"""The ARCOS emulator's real transports: TCP and a pseudo-terminal in-process, and the CLI.

These poll real sockets and ptys with a deadline; they assert what arrives, never how fast.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import serial

from adacov.drivers.arcos import protocol as p
from adacov.drivers.arcos.emulator import OPEN, WAIT_SYNC, PtyServer, TcpServer

pytestmark = pytest.mark.integration
SYNC = [p.encode_command(c) for c in (0, 1, 2)]
DEADLINE_S = 5.0


def wait_for(cond: Callable[[], bool], what: str) -> None:
    end = time.monotonic() + DEADLINE_S
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def read_until(
    recv: Callable[[], bytes], parser: p.PacketParser, n: int, kind: Callable[[int], bool]
) -> list[p.Packet]:
    """Read until ``n`` packets whose type satisfies ``kind`` have arrived."""
    got: list[p.Packet] = []
    end = time.monotonic() + DEADLINE_S
    while len(got) < n:
        if time.monotonic() > end:
            raise AssertionError(f"only {len(got)} of {n} packets arrived")
        got += [pk for pk in parser.feed(recv()) if kind(pk.type)]
    return got


def sock_recv(sock: socket.socket) -> Callable[[], bytes]:
    def recv() -> bytes:
        r, _, _ = select.select([sock], [], [], 0.1)
        if not r:
            return b""
        data = sock.recv(4096)
        if not data:
            raise ConnectionError("emulator closed the connection")
        return data

    return recv


def handshake(write: Callable[[bytes], object], recv: Callable[[], bytes]) -> p.Packet:
    parser = p.PacketParser()
    reply = None
    for n, pkt in enumerate(SYNC):
        write(pkt)
        (reply,) = read_until(recv, parser, 1, n.__eq__)
    write(p.encode_command(p.Cmd.OPEN, 1))
    assert reply is not None
    return reply


def test_tcp_server_handshake_sips_and_one_client_at_a_time() -> None:
    with TcpServer("127.0.0.1", 0, name="tcp-emu") as server:
        assert server.url == f"socket://127.0.0.1:{server.port}"
        with socket.create_connection(("127.0.0.1", server.port), timeout=2) as sock:
            recv = sock_recv(sock)
            ident = handshake(sock.sendall, recv)
            assert ident.payload == b"tcp-emu\x00Pioneer\x00p3at-sh\x00"
            sips = read_until(recv, p.PacketParser(), 3, lambda t: t in p.SIP_TYPES)
            assert len(sips) == 3 and server.emulator.state == OPEN
            with socket.create_connection(("127.0.0.1", server.port), timeout=2) as second:
                second.settimeout(DEADLINE_S)
                assert second.recv(100) == b""  # closed at once: one client at a time
            assert server.clients_rejected == 1
        wait_for(lambda: server.emulator.state == WAIT_SYNC, "the session to end on disconnect")
        with socket.create_connection(("127.0.0.1", server.port), timeout=2) as sock:
            handshake(sock.sendall, sock_recv(sock))  # a new client starts from SYNC0
            wait_for(lambda: server.emulator.state == OPEN, "the second session")
        assert server.errors == 0


def test_tcp_drop_connection_and_silence() -> None:
    with TcpServer("127.0.0.1", 0) as server:
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=2)
        recv = sock_recv(sock)
        handshake(sock.sendall, recv)
        read_until(recv, p.PacketParser(), 1, lambda t: t in p.SIP_TYPES)
        server.silent = True  # the setter holds the server's lock
        dropped = server.emulator.stats["dropped_out"]
        # a SIP period of silence on the emulator's side: what it wrote before is in the socket
        wait_for(lambda: server.emulator.stats["dropped_out"] > dropped, "silence")
        while select.select([sock], [], [], 0.3)[0]:
            assert sock.recv(4096)  # still connected, only stale bytes arrive
        server.silent = False
        read_until(recv, p.PacketParser(), 1, lambda t: t in p.SIP_TYPES)
        server.drop_connection()
        with pytest.raises(ConnectionError):
            read_until(recv, p.PacketParser(), 1000, lambda t: True)
        sock.close()
        assert server.emulator.state == WAIT_SYNC


def test_pty_server_acts_like_a_serial_cable() -> None:
    with PtyServer(name="pty-emu") as server:
        assert os.path.exists(server.path)
        port = serial.serial_for_url(server.path, baudrate=9600, timeout=0.1)
        ident = handshake(port.write, lambda: port.read(4096))
        assert ident.payload.startswith(b"pty-emu\x00")
        port.write(b"WMS2\r" + p.encode_command(p.Cmd.CONFIG, 1))  # junk first, as ARIA sends
        cfg = read_until(lambda: port.read(4096), p.PacketParser(), 1, lambda t: t == 0x20)
        assert p.decode_config(cfg[0].payload).sip_cycle == 100
        port.close()  # unplugging a serial cable does not end the session
        sent = server.emulator.stats["sips_sent"]
        wait_for(lambda: server.emulator.stats["sips_sent"] >= sent + 3, "SIPs into the void")
        assert server.emulator.state == OPEN
        port = serial.serial_for_url(server.path, baudrate=9600, timeout=0.1)
        port.reset_input_buffer()
        read_until(lambda: port.read(4096), p.PacketParser(), 2, lambda t: t in p.SIP_TYPES)
        port.write(p.encode_command(p.Cmd.CLOSE, 1))
        wait_for(lambda: server.emulator.state == WAIT_SYNC, "CLOSE")
        port.close()
        assert server.errors == 0 and server.bytes_in > 0


def start_cli(*args: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "adacov.tools.cli", "arcos-emulator", *args],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 20.0)
    assert ready, "the emulator printed nothing"
    return proc, proc.stdout.readline().strip()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_cli_tcp_serves_and_exits_cleanly(sig: signal.Signals) -> None:
    proc, url = start_cli("--tcp", "127.0.0.1:0", "--name", "cli-emu")
    try:
        assert url.startswith("socket://127.0.0.1:")
        port = int(url.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port), timeout=2) as sock:
            ident = handshake(sock.sendall, sock_recv(sock))
            assert ident.payload == b"cli-emu\x00Pioneer\x00p3at-sh\x00"
        proc.send_signal(sig)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cli_pty_prints_the_slave_path(tmp_path: Path) -> None:
    link = tmp_path / "p3at"
    proc, path = start_cli("--pty", "--sonar", "--link", str(link))
    try:
        assert path.startswith("/dev/") and os.path.exists(path)
        assert os.path.realpath(link) == os.path.realpath(path)
        port = serial.serial_for_url(str(link), baudrate=9600, timeout=0.1)
        handshake(port.write, lambda: port.read(4096))
        sip = read_until(lambda: port.read(4096), p.PacketParser(), 1, lambda t: t == 0x32)[0]
        assert len(sip.raw) == 89  # sonar on
        port.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        assert not link.is_symlink()  # removed on exit
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cli_rejects_a_busy_port() -> None:
    with TcpServer("127.0.0.1", 0) as server:
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "adacov.tools.cli",
                "arcos-emulator",
                "--tcp",
                f"127.0.0.1:{server.port}",
            ],
            capture_output=True,
            text=True,
            timeout=30,
        )
    assert result.returncode == 1
    assert "cannot serve" in result.stderr
