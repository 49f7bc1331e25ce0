#!/usr/bin/env python3
"""Share one OMSP (ODiSI) stream among several TCP clients.

`clf-rig sim`'s interrogator, like odisi's simulator, serves one client at a time, and what a
real ODiSI 6000 does with several clients is not documented. This relay holds the one
connection to the interrogator and copies its bytes, unchanged, to every client. It waits for
`--clients N` clients before it connects upstream, so each of them sees the stream from its
first byte (the acknowledgement and the metadata); a client that joins later starts mid-stream
and resynchronises on the next frame (the OMSP decoder counts the bytes it skipped). A slow
client is dropped rather than allowed to stall the others. Prints the listening port on stdout,
then relays until the interrogator closes the connection or SIGTERM/SIGINT.

Usage: omsp_fanout.py --upstream HOST:PORT [--clients N] [--port P]
"""

import argparse
import asyncio
import signal
import sys

MAX_BUFFERED = 8 * 1024 * 1024  # bytes queued for one client before it is dropped


async def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--upstream", required=True, help="interrogator HOST:PORT")
    ap.add_argument(
        "--clients", type=int, default=1, help="clients to wait for before connecting"
    )
    ap.add_argument(
        "--port", type=int, default=0, help="port to listen on (0: any free port)"
    )
    a = ap.parse_args()
    host, _, port = a.upstream.rpartition(":")
    clients: list[asyncio.StreamWriter] = []
    enough = asyncio.Event()

    async def on_client(
        _reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        clients.append(writer)
        print(
            f"omsp_fanout: client {len(clients)} connected", file=sys.stderr, flush=True
        )
        if len(clients) >= a.clients:
            enough.set()

    server = await asyncio.start_server(on_client, "127.0.0.1", a.port)
    print(server.sockets[0].getsockname()[1], flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for s in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(s, stop.set)

    async def relay() -> None:
        await enough.wait()
        reader, up = await asyncio.open_connection(host or "127.0.0.1", int(port))
        while chunk := await reader.read(65536):
            for w in list(clients):
                if w.is_closing() or w.transport.get_write_buffer_size() > MAX_BUFFERED:
                    print("omsp_fanout: dropping a client", file=sys.stderr, flush=True)
                    clients.remove(w)
                    w.close()
                    continue
                w.write(chunk)
        up.close()

    task = asyncio.ensure_future(relay())
    waiter = asyncio.ensure_future(stop.wait())
    await asyncio.wait({task, waiter}, return_when=asyncio.FIRST_COMPLETED)
    for w in clients:
        w.close()
    server.close()
    if task.done() and task.exception() is not None:
        print(f"omsp_fanout: {task.exception()}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
