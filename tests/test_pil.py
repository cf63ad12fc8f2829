"""Processor in the loop: the exported MPC on QEMU's STM32F405 balances the simulated cube.

Needs arm-none-eabi-gcc with newlib, qemu-system-arm and a host cc.  Without
them the tests skip, unless the environment variable CI is set: then they
fail with the install hint (a CI machine must run them).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cubex_pin.embedded import pil
from cubex_pin.hardware import protocol as P

#: keys pil.json promises (the report of cubex_pin.embedded.pil.summarize)
KEYS = ("system", "outcome", "success", "fell", "fall_time_s", "steps_run", "currents",
        "u0_difference", "instructions_per_period", "link", "mpc_iterations")
#: CURRENT_COMMAND carries int16 mA: the MCU's and the host's float32 currents can differ
#: in their last bits (newlib's against glibc's libm), which flips at most one rounding;
#: 1e-12 A more for the float64 round-off of the mA -> A scaling.
REPLAY_TOL_A = 1e-3 + 1e-12


@pytest.fixture(scope="module")
def corner_run(firmware_tools, tmp_path_factory):
    out = tmp_path_factory.mktemp("pil_corner")
    record = pil.run_pil("corner", 2.0, out, workdir=out / "build", progress=False)
    return record, out


def test_short_corner_pil_run_balances(corner_run):
    record, out = corner_run
    assert record["outcome"] == "balanced" and record["success"] and not record["fell"]
    assert record["steps_run"] == record["steps_requested"] == 125  # 2 s / 16 ms
    assert record["armed_at_s"] is not None and record["armed_at_s"] < 0.1
    assert record["max_tilt_deg"] < 3.0  # from 2 deg, the controller must not let it grow
    assert 0.0 < record["currents"]["max_abs_A"] <= 4.0  # it acted, within the ESCON limit


def test_pil_json_has_the_promised_keys_and_the_plot(corner_run):
    record, out = corner_run
    on_disk = json.loads((out / "pil.json").read_text())
    assert on_disk == json.loads(json.dumps(record))
    assert all(k in on_disk for k in KEYS)
    assert (out / "pil.png").stat().st_size > 10_000  # a real figure, not an empty canvas


def test_u0_matches_the_host_build_of_the_same_library(corner_run):
    diff = corner_run[0]["u0_difference"]
    assert diff["replay"]["steps"] == 125
    assert diff["replay"]["max_abs_A"] <= REPLAY_TOL_A
    # closed loop: after a flipped rounding the two plants differ by 1 mA for a period;
    # the stable loop keeps the trajectories together, 0.1 A (2.5 % of the ±4 A range)
    # bounds that drift by far, while a wrong target build would move amperes
    assert diff["closed_loop"]["steps"] == 125
    assert diff["closed_loop"]["max_abs_A"] <= 0.1
    assert diff["host_outcome"] == "balanced"


def test_link_is_clean_and_counts_every_period(corner_run):
    record = corner_run[0]
    host, mcu = record["link"]["host"], record["link"]["mcu"]
    # host -> MCU: HELLO, CONFIG, 125 samples, the closing HEARTBEAT; the MCU counts the
    # HEARTBEAT before it answers it, and the handshake waits until its USART is up
    assert host["frames_sent"] == mcu["rx_frames_ok"] == 128
    assert host["crc_errors"] == host["cobs_errors"] == mcu["crc_errors"] == 0
    assert mcu["other_errors"] == 0 and host["timeouts"] == 0
    # MCU -> host: one command per sample, the HELLO reply, the STATUS replies (CONFIG,
    # HEARTBEAT) and any on a flag change; the boot HELLO arrives or not (QEMU's pty)
    assert host["frames_ok"] >= 125 + 3


def test_instructions_per_period_are_counted(corner_run):
    ipp = corner_run[0]["instructions_per_period"]
    assert ipp["n"] == 125
    assert 1_000 < ipp["min"] <= ipp["max"]  # an MPC period is more than a few instructions
    assert ipp["max_fraction_of_period"] == pytest.approx(ipp["max"] / (0.016 * 168e6))


def test_dead_qemu_is_a_clear_error(corner_run):
    from cubex_pin.embedded.qemu import QemuError

    out = corner_run[1]
    link = pil.QemuLink(out / "build" / "pil.elf", timeout_s=5.0)
    try:
        link.proc.kill()
        link.proc.wait()
        with pytest.raises(QemuError, match="QEMU exited"):
            link.handshake(P.Config())
    finally:
        link.close()


def test_a_corrupt_sample_is_counted_and_never_answered(corner_run):
    """The firmware's own handling (its host build): a bad frame gets no command."""
    link = pil.HostLink(corner_run[1] / "build" / "libpil_host.so", timeout_s=0.2)
    link.handshake(P.Config())
    backend, initial = pil.make_plant("corner", 1.0)
    sample = pil.make_sample(0, backend.reset(initial), backend.Ts, -1)
    frame = bytearray(P.encode_frame(sample))
    frame[10] ^= 0x41 if frame[10] == 0x40 else 0x40  # one corrupted byte, never a 0x00
    link._write(bytes(frame))
    with pytest.raises(pil.PilTimeout):
        link.wait(P.CurrentCommand)
    cmd, info = link.controller(sample)  # the intact frame is answered
    assert cmd.sample_seq == 0 and info["status"] in pil.STATUS_NAMES
    status = link.final_status()
    assert status.crc_errors + status.cobs_errors == 1
    assert status.rx_frames_ok == 4  # HELLO, CONFIG, the intact sample, HEARTBEAT


def test_a_host_of_another_major_is_refused(corner_run):
    link = pil.HostLink(corner_run[1] / "build" / "libpil_host.so", timeout_s=0.2)
    link.send(P.Hello(role=P.Role.HOST, protocol_major=2))
    assert link.wait(P.Hello).protocol_major == P.PROTOCOL_MAJOR  # it says what it speaks
    link.send(P.Config())
    status = link.wait(P.Status)
    assert status.fault == P.FaultCode.VERSION_MISMATCH and status.status & P.StatusFlags.FAULT
    backend, initial = pil.make_plant("corner", 1.0)
    link.send(pil.make_sample(0, backend.reset(initial), backend.Ts, -1))
    with pytest.raises(pil.PilTimeout):  # never a command, armed or not
        link.wait(P.CurrentCommand)


def _timeout_after(n: int):
    calls = []

    def controller(sample):
        calls.append(sample.seq)
        if len(calls) > n:
            raise pil.PilTimeout("no CurrentCommand within 0.1 s")
        cmd = P.CurrentCommand(sample.seq, sample.seq, (0, 0, 0), int(P.CommandFlags.ARM))
        return cmd, {"status": pil.CUBEX_OK, "iter": 0, "trip": 0, "count": 1}
    return controller


def _link_stats(timeouts: int) -> dict:
    return {"host": {"timeouts": timeouts}, "mcu": None}


def test_a_timeout_is_reported_as_such_never_as_success():
    backend, initial = pil.make_plant("edge", 1.0)
    trace = pil.run_loop(backend, initial, 10, _timeout_after(4), progress=False)
    assert trace.outcome == "timeout" and len(trace.t_s) == 4
    record = pil.summarize("edge", 10 * backend.Ts, backend.Ts, trace, trace,
                           trace.current_A, _link_stats(1))
    assert record["outcome"] == "timeout" and record["success"] is False


def test_a_safety_trip_is_reported_as_such_never_as_success():
    def latched(sample):
        status = pil.CUBEX_LATCHED if sample.seq == 3 else pil.CUBEX_OK
        cmd = P.CurrentCommand(sample.seq, sample.seq, (0, 0, 0),
                               int(P.CommandFlags.ARM) if status == pil.CUBEX_OK else 0)
        return cmd, {"status": status, "iter": 0, "trip": 1, "count": 1}

    backend, initial = pil.make_plant("edge", 1.0)
    trace = pil.run_loop(backend, initial, 10, latched, progress=False)
    assert trace.outcome == "safety_trip" and "trip 1" in trace.detail
    record = pil.summarize("edge", 10 * backend.Ts, backend.Ts, trace, trace,
                           trace.current_A, _link_stats(0))
    assert record["success"] is False and record["fell"] is False


def test_a_fall_is_reported_with_its_time_never_as_success():
    def armed_but_idle(sample):  # arms and applies 0 A: the edge falls from 2 deg
        cmd = P.CurrentCommand(sample.seq, sample.seq, (0, 0, 0), int(P.CommandFlags.ARM))
        return cmd, {"status": pil.CUBEX_OK, "iter": 0, "trip": 0, "count": 1}

    backend, initial = pil.make_plant("edge", 2.0)
    trace = pil.run_loop(backend, initial, 400, armed_but_idle, progress=False)
    assert trace.outcome == "fell" and 0.0 < trace.fall_time_s < 400 * backend.Ts
    record = pil.summarize("edge", 400 * backend.Ts, backend.Ts, trace, trace,
                           trace.current_A, _link_stats(0))
    assert record["fell"] and not record["success"]
    assert record["fall_time_s"] == trace.fall_time_s


def test_samples_carry_the_raw_sensors_in_protocol_layout():
    backend, initial = pil.make_plant("corner", 1.0)
    readings = backend.reset(initial)
    sample = pil.make_sample(0, readings, backend.Ts, -1)
    raw = readings.sensors
    assert [list(m.accel) for m in sample.imus] == raw.accel_counts.astype(int).tolist()
    assert [list(m.gyro) for m in sample.imus] == raw.gyro_counts.astype(int).tolist()
    assert P.decode_frame(P.encode_frame(sample)) == sample  # valid on the wire
    # at rest on the corner the accelerometers see ~1 g in their own frames
    g = np.linalg.norm(raw.accel_m_s2(), axis=1)
    assert np.allclose(g, 9.81, atol=0.05)  # 1 g within a few LSB of noise and misalignment


@pytest.mark.slow
def test_ten_second_corner_pil_run_balances(firmware_tools, tmp_path):
    record = pil.run_pil("corner", 10.0, tmp_path, progress=False)
    assert record["success"] and record["steps_run"] == 625
    assert record["u0_difference"]["replay"]["max_abs_A"] <= REPLAY_TOL_A
