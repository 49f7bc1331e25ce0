"""scripts/omsp_fanout.py: one upstream stream copied, byte for byte, to every client.

An upstream stand-in (a loopback TCP server in this test) sends NUL-terminated frames in
uneven chunks once one connection arrives; the relay waits for both of its clients before it
connects upstream, so each client must receive the whole stream, identical to what was sent,
and the relay must end (exit 0) when the upstream closes.

Run: $VENV/bin/python -m pytest tests/python/test_omsp_fanout.py
"""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
FANOUT = REPO / "scripts" / "omsp_fanout.py"

# A stream of OMSP-like frames: JSON text, 4 hex checksum characters, NUL.
STREAM = b"".join(
    b'{"message type":"measurement","sequence number":%d,"data":[%d.5]}\r\n0000\x00'
    % (i, i)
    for i in range(2000)
)


def upstream() -> tuple[int, threading.Thread, list[int]]:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    connections: list[int] = []

    def serve() -> None:
        conn, _ = srv.accept()
        connections.append(1)
        step = 1
        i = 0
        while i < len(STREAM):
            conn.sendall(STREAM[i : i + step])
            i += step
            step = step * 7 % 4093 + 1  # uneven chunks, frames cut anywhere
        conn.close()
        srv.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    return port, t, connections


def read_all(sock: socket.socket, out: list[bytes]) -> None:
    chunks = []
    while data := sock.recv(65536):
        chunks.append(data)
    out.append(b"".join(chunks))


def test_every_client_gets_the_whole_stream_unchanged() -> None:
    port, server, connections = upstream()
    relay = subprocess.Popen(
        [
            sys.executable,
            str(FANOUT),
            "--upstream",
            f"127.0.0.1:{port}",
            "--clients",
            "2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert relay.stdout is not None
        relay_port = int(relay.stdout.readline())
        received: list[list[bytes]] = [[], []]
        readers = []
        first = socket.create_connection(("127.0.0.1", relay_port), timeout=30)
        # Not upstream before the second client: nobody misses the start of the stream.
        server.join(0.5)
        assert not connections, "the relay connected upstream with one client of two"
        second = socket.create_connection(("127.0.0.1", relay_port), timeout=30)
        for sock, out in zip((first, second), received, strict=True):
            t = threading.Thread(target=read_all, args=(sock, out))
            t.start()
            readers.append(t)
        assert relay.wait(timeout=30) == 0, relay.stderr.read() if relay.stderr else ""
        for t in readers:
            t.join(timeout=30)
        for out in received:
            assert out == [STREAM]
        first.close()
        second.close()
    finally:
        if relay.poll() is None:
            relay.kill()
            relay.wait()
