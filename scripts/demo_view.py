#!/usr/bin/env python3
"""Print estimate JSON lines (`clf-rig record --infer --estimates`, `clf-rig infer`) as a table.

One row every `--every` seconds of frame time, and a row whenever the estimated or the true
contact changes. Reads stdin until it closes; with a second argument, copies every line to that
file. Usage: demo_view.py [EVERY_S] [COPY.jsonl]
"""

import json
import sys


def f(v, spec):
    return (
        format(v, spec)
        if isinstance(v, (int, float))
        else "-".rjust(len(format(0.0, spec)))
    )


def main() -> None:
    every_s = float(sys.argv[1]) if len(sys.argv) > 1 else 0.5
    copy = open(sys.argv[2], "w") if len(sys.argv) > 2 else None  # noqa: SIM115
    print(
        f"{'t s':>6} | {'P(c)':>5} {'contact':>7} {'loc mm':>7} {'force N':>8} {'motor':>10}"
        f" | {'truth':>5} {'loc mm':>7} {'force N':>8}",
        flush=True,
    )
    print("-" * 82, flush=True)
    t0 = None
    last_row = None
    last_state = None
    for raw in sys.stdin:
        if copy is not None:
            copy.write(raw)
        try:
            e = json.loads(raw)
        except json.JSONDecodeError:
            continue
        t = e["time_ns"] / 1e9
        t0 = t if t0 is None else t0
        truth = e.get("truth") or {}
        state = (e["contact"], truth.get("contact"))
        if last_row is not None and t - last_row < every_s and state == last_state:
            continue
        last_row, last_state = t, state
        tc = truth.get("contact")
        print(
            f"{t - t0:6.1f} | {e['contact_probability']:5.2f} {('yes' if e['contact'] else 'no'):>7}"
            f" {f(e.get('location_mm'), '7.1f')} {f(e.get('force_n'), '8.4f')} {e['motor']:>10}"
            f" | {('-' if tc is None else 'yes' if tc else 'no'):>5}"
            f" {f(truth.get('location_mm'), '7.1f')} {f(truth.get('force_n'), '8.4f')}",
            flush=True,
        )


if __name__ == "__main__":
    main()
