"""Cross-check of the simulated XM430 and the Rust driver against ROBOTIS' own `dynamixel_sdk`.

1. The SDK (PacketHandler(2.0), PortHandler on the simulator's pty at 57 600 baud) pings the
   simulated servo and reads/writes Torque Enable, Goal Position and Present Position; the replies
   behave as a real XM430's (model number, values, motion to the goal, Access Error for EEPROM
   writes while torque is on and for writes to read-only items).
2. The same sequence of operations is performed once with the SDK and once with the Rust driver
   (`examples/xm430_ops.rs`), each against a fresh simulator that captures every byte it
   receives (`examples/xm430_sim.rs --capture`). The two captures must be identical.

Needs: cargo on PATH, and the `dynamixel-sdk` and `pytest` pip packages.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import dynamixel_sdk as dxl  # pip install dynamixel-sdk (not skipped when missing: it fails)
import dynamixel_sdk.port_handler as sdk_port_handler
import pytest

REPO = Path(__file__).resolve().parents[2]
BAUD = 57600
DXL_ID = 1


@pytest.fixture(scope="module")
def examples() -> Path:
    subprocess.run(
        ["cargo", "build", "-p", "actuator", "--examples"],
        cwd=REPO,
        check=True,
    )
    meta = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps"],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    )
    return Path(json.loads(meta.stdout)["target_directory"]) / "debug" / "examples"


class Sim:
    """A running `xm430_sim` example; stops when its stdin is closed."""

    def __init__(self, examples: Path, capture: Path | None = None) -> None:
        cmd = [str(examples / "xm430_sim")]
        if capture is not None:
            cmd += ["--capture", str(capture)]
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        line = self.proc.stdout.readline()
        assert line, "simulator printed nothing"
        info = json.loads(line)
        self.pty: str = info["pty"]
        self.model_number: int = info["model_number"]

    def close(self) -> None:
        if self.proc.stdin:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        assert self.proc.returncode == 0, (
            f"simulator exited with {self.proc.returncode}"
        )


def open_sdk(path: str):
    # The SDK waits `bytes x 10 / baud + 2 x LATENCY_TIMER + 2` ms for a reply (LATENCY_TIMER =
    # 16 ms, the FTDI default). A loaded CI machine can take longer than that to schedule the
    # simulator, and the SDK's reader busy-waits, so allow more; the bytes sent do not change.
    sdk_port_handler.LATENCY_TIMER = 100
    port = dxl.PortHandler(path)
    assert port.openPort()
    assert port.setBaudRate(BAUD)
    return port, dxl.PacketHandler(2.0)


def ok(result: int, error: int, packet) -> None:
    assert result == dxl.COMM_SUCCESS, packet.getTxRxResult(result)
    assert error == 0, packet.getRxPacketError(error)


def test_sdk_sees_a_real_xm430(examples: Path) -> None:
    sim = Sim(examples)
    port, ph = open_sdk(sim.pty)
    try:
        model, result, error = ph.ping(port, DXL_ID)
        ok(result, error, ph)
        assert model == 1020 == sim.model_number

        # No other id answers.
        _, result, _ = ph.ping(port, 7)
        assert result == dxl.COMM_RX_TIMEOUT

        torque, result, error = ph.read1ByteTxRx(port, DXL_ID, 64)
        ok(result, error, ph)
        assert torque == 0

        # Extended position mode (EEPROM) while torque is off: accepted.
        ok(*ph.write1ByteTxRx(port, DXL_ID, 11, 4), ph)
        ok(*ph.write4ByteTxRx(port, DXL_ID, 112, 200), ph)  # Profile Velocity
        ok(*ph.write4ByteTxRx(port, DXL_ID, 108, 50), ph)  # Profile Acceleration
        ok(*ph.write1ByteTxRx(port, DXL_ID, 64, 1), ph)
        torque, result, error = ph.read1ByteTxRx(port, DXL_ID, 64)
        ok(result, error, ph)
        assert torque == 1

        # EEPROM while torque is on: Access Error (7) in the status packet.
        result, error = ph.write1ByteTxRx(port, DXL_ID, 11, 3)
        assert result == dxl.COMM_SUCCESS
        assert error == 7, ph.getRxPacketError(error)
        # Read-only item: Access Error.
        result, error = ph.write4ByteTxRx(port, DXL_ID, 132, 5)
        assert result == dxl.COMM_SUCCESS
        assert error == 7

        start, result, error = ph.read4ByteTxRx(port, DXL_ID, 132)
        ok(result, error, ph)
        assert start == 0

        goal = 6000  # more than one turn: extended position mode
        ok(*ph.write4ByteTxRx(port, DXL_ID, 116, goal), ph)
        read_goal, result, error = ph.read4ByteTxRx(port, DXL_ID, 116)
        ok(result, error, ph)
        assert read_goal == goal

        moving, result, error = ph.read1ByteTxRx(port, DXL_ID, 122)
        ok(result, error, ph)
        assert moving == 1
        deadline = time.monotonic() + 10.0
        positions = []
        while time.monotonic() < deadline:
            pos, result, error = ph.read4ByteTxRx(port, DXL_ID, 132)
            ok(result, error, ph)
            positions.append(pos)
            moving, result, error = ph.read1ByteTxRx(port, DXL_ID, 122)
            ok(result, error, ph)
            if not moving:
                break
        assert not moving, "did not arrive"
        assert positions == sorted(positions), "moves monotonically toward the goal"
        assert len(set(positions)) > 2, "moves through intermediate positions"
        final, result, error = ph.read4ByteTxRx(port, DXL_ID, 132)
        ok(result, error, ph)
        assert final == goal
        status, result, error = ph.read1ByteTxRx(port, DXL_ID, 123)
        ok(result, error, ph)
        assert status & 0x01, "in position"
        assert (status >> 4) & 0x03 == 0x03, "trapezoidal profile"

        # Negative goals read back as two's complement.
        ok(*ph.write4ByteTxRx(port, DXL_ID, 116, (-100) & 0xFFFFFFFF), ph)
        read_goal, result, error = ph.read4ByteTxRx(port, DXL_ID, 116)
        ok(result, error, ph)
        assert read_goal == (-100) & 0xFFFFFFFF

        ok(*ph.write1ByteTxRx(port, DXL_ID, 64, 0), ph)
    finally:
        port.closePort()
        sim.close()


def sdk_sequence(path: str) -> list[dict]:
    """The cross-check sequence; `examples/xm430_ops.rs` performs the same operations."""
    port, ph = open_sdk(path)
    out = []
    try:
        model, result, error = ph.ping(port, DXL_ID)
        ok(result, error, ph)
        out.append({"op": "ping", "value": model})
        torque, result, error = ph.read1ByteTxRx(port, DXL_ID, 64)
        ok(result, error, ph)
        out.append({"op": "read_torque", "value": torque})
        ok(*ph.write1ByteTxRx(port, DXL_ID, 64, 1), ph)
        out.append({"op": "torque_on", "value": None})
        pos, result, error = ph.read4ByteTxRx(port, DXL_ID, 132)
        ok(result, error, ph)
        out.append({"op": "read_present", "value": pos})
        ok(*ph.write4ByteTxRx(port, DXL_ID, 116, 2048), ph)
        out.append({"op": "write_goal", "value": None})
        goal, result, error = ph.read4ByteTxRx(port, DXL_ID, 116)
        ok(result, error, ph)
        out.append({"op": "read_goal", "value": goal})
        result, error = ph.write1ByteTxRx(port, DXL_ID, 11, 4)
        assert result == dxl.COMM_SUCCESS
        out.append({"op": "eeprom_with_torque", "error": error})
        ok(*ph.write1ByteTxRx(port, DXL_ID, 64, 0), ph)
        out.append({"op": "torque_off", "value": None})
        ok(*ph.write1ByteTxRx(port, DXL_ID, 11, 4), ph)
        out.append({"op": "eeprom_mode4", "value": None})
        mode, result, error = ph.read1ByteTxRx(port, DXL_ID, 11)
        ok(result, error, ph)
        out.append({"op": "read_mode", "value": mode})
        ok(*ph.write1ByteTxRx(port, DXL_ID, 64, 0), ph)
        out.append({"op": "shutdown", "value": None})
    finally:
        port.closePort()
    return out


def test_rust_driver_sends_the_sdk_bytes(examples: Path, tmp_path: Path) -> None:
    sdk_capture = tmp_path / "sdk.bin"
    rust_capture = tmp_path / "rust.bin"

    sim = Sim(examples, capture=sdk_capture)
    try:
        sdk_results = sdk_sequence(sim.pty)
    finally:
        sim.close()

    sim = Sim(examples, capture=rust_capture)
    try:
        run = subprocess.run(
            [
                str(examples / "xm430_ops"),
                "--port",
                sim.pty,
                "--baud",
                str(BAUD),
                "--margin-ms",
                "200",
            ],
            check=True,
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        sim.close()
    rust_results = [
        json.loads(line) for line in run.stdout.splitlines() if line.strip()
    ]

    sdk_bytes = sdk_capture.read_bytes()
    rust_bytes = rust_capture.read_bytes()
    # Eleven instruction packets, the first the e-Manual's ping.
    assert sdk_bytes.count(bytes.fromhex("FFFFFD00")) == len(sdk_results) == 11
    assert sdk_bytes.startswith(bytes.fromhex("FFFFFD0001030001194E"))
    assert rust_bytes == sdk_bytes, (
        f"captures differ:\n sdk  {sdk_bytes.hex(' ')}\n rust {rust_bytes.hex(' ')}"
    )

    assert [r["op"] for r in rust_results] == [r["op"] for r in sdk_results]
    for rust, sdk in zip(rust_results, sdk_results):
        if "error" in sdk:
            assert rust["ok"] is False and rust["error"] == sdk["error"] == 7, (
                rust,
                sdk,
            )
        else:
            assert rust["ok"] is True, rust
            assert rust["value"] == sdk["value"], (rust, sdk)
