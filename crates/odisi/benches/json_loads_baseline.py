"""Baseline for the odisi decode bench: Python's json.loads on the same frame bytes.

Usage: python json_loads_baseline.py FRAME_FILE [FRAME_FILE ...]

Each FRAME_FILE holds one OMSP frame (JSON + CRLF + 4 hex + NUL) as written by
`cargo bench -p odisi --bench decode`. The JSON part (without the 7-byte trailer, so
json.loads does less work than the Rust decoder, which also frames and checks the CRC) is
parsed repeatedly; one line per file is printed:

    <file> wall_median_us=<...> wall_min_us=<...> cpu_median_us=<...> runs=<n>

wall = time.perf_counter, cpu = time.thread_time (the thread's CPU time), per call, median
over batches of ~10 ms.
"""

import json
import statistics
import sys
import time


def measure(raw: bytes, target_s: float = 3.0) -> tuple[float, float, float, int]:
    text = raw[: raw.rindex(b"\r\n")]
    json.loads(text)  # warm up, and check it parses
    # Calibrate a batch size that takes ~10 ms, then time batches for target_s.
    batch = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(batch):
            json.loads(text)
        dt = time.perf_counter() - t0
        if dt > 0.01:
            break
        batch *= 2
    wall = []
    cpu = []
    deadline = time.perf_counter() + target_s
    while time.perf_counter() < deadline:
        t0 = time.perf_counter()
        c0 = time.thread_time()
        for _ in range(batch):
            json.loads(text)
        cpu.append((time.thread_time() - c0) / batch)
        wall.append((time.perf_counter() - t0) / batch)
    return (
        statistics.median(wall) * 1e6,
        min(wall) * 1e6,
        statistics.median(cpu) * 1e6,
        len(wall) * batch,
    )


def main() -> None:
    for path in sys.argv[1:]:
        with open(path, "rb") as f:
            raw = f.read()
        med, lo, cpu, n = measure(raw)
        print(
            f"{path} wall_median_us={med:.3f} wall_min_us={lo:.3f} "
            f"cpu_median_us={cpu:.3f} runs={n}"
        )


if __name__ == "__main__":
    main()
