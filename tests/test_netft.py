"""The ATI Net F/T's RDT protocol: the bytes as the manual lays them out, and the real client
against the emulator over UDP on loopback (streaming, calibration, the sample's age, a
garbled datagram, lost records, a status fault, stopping, nothing listening)."""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest

from polling import until
from ftcollect.errors import SensorError
from ftcollect.hardware.netft import Calibration, NetFTEmulator, NetFTSensor, RdtCommand, RdtRecord
from ftcollect.hardware.netft.protocol import decode_request, encode_request

WRENCH = np.array([1.5, -2.25, 30.0, 0.125, -0.5, 0.0625])


def test_the_bytes_are_the_manuals():
    # request: 0x1234, command, count, network byte order
    assert encode_request(RdtCommand.STREAM, 0) == bytes.fromhex("1234 0002 00000000")
    assert encode_request(RdtCommand.STOP, 0) == bytes.fromhex("1234 0000 00000000")
    assert decode_request(bytes.fromhex("1234 0002 0000000a")) == (RdtCommand.STREAM, 10)
    # record: rdt_sequence, sequence, status (uint32), then six int32 counts
    raw = bytes.fromhex("00000007 00000100 00000000 000f4240 fff0bdc0 00000000 00000001 ffffffff 7fffffff")
    r = RdtRecord.decode(raw)
    assert (r.rdt_sequence, r.ft_sequence, r.status) == (7, 256, 0)
    assert r.counts == (1_000_000, -1_000_000, 0, 1, -1, 2**31 - 1)
    assert r.encode() == raw
    np.testing.assert_allclose(Calibration().wrench(r.counts)[:2], [1.0, -1.0])


@pytest.mark.parametrize("data, says", [
    (bytes.fromhex("4321 0002 00000000"), "starts with 0x1234"),
    (bytes.fromhex("1234 0009 00000000"), "unknown RDT command 0x0009"),
    (bytes.fromhex("1234 0002"), "8 bytes"),
])
def test_a_bad_request_says_what_is_wrong(data, says):
    with pytest.raises(SensorError, match=says):
        decode_request(data)


def test_a_record_of_another_length_is_refused():
    with pytest.raises(SensorError, match="36 bytes, this one 35"):
        RdtRecord.decode(bytes(35))


def test_calibration_rounds_and_saturates_like_the_sensor():
    cal = Calibration(counts_per_force=1_000_000, counts_per_torque=1_000)
    c = cal.counts(np.array([1e6, -0.4e-6, 0.6e-6, 1.0, 2.0, -3.0]))
    assert c == (2**31 - 1, 0, 1, 1000, 2000, -3000)


def test_the_client_streams_the_emulators_wrench_with_its_age():
    cal = Calibration(counts_per_force=1_000_000, counts_per_torque=1_000_000)
    with NetFTEmulator(lambda: WRENCH, rate=1000.0, calibration=cal) as sensor:
        with NetFTSensor(*sensor.address, calibration=cal) as ft:
            assert until(lambda: ft.records >= 50)
            s = ft.latest()
            np.testing.assert_allclose(s.wrench, WRENCH, atol=1e-6)        # one count
            assert s.status == 0 and s.age() < 0.5
            first = s.sequence
            assert until(lambda: ft.latest().sequence > first)          # the sensor's clock runs
            assert ft.garbled == ft.lost == ft.faults == 0
        # told to stop
        assert until(lambda: [c for c, _ in sensor.requests] == [RdtCommand.STREAM, RdtCommand.STOP])


def test_garbled_lost_and_faulty_records_are_counted_and_the_stream_goes_on():
    with NetFTEmulator(lambda: WRENCH, rate=1000.0) as sensor:
        with NetFTSensor(*sensor.address) as ft:
            sensor.garble(3)
            sensor.drop(5)
            assert until(lambda: ft.garbled == 3 and ft.lost == 5 + 3)   # a garbled record's number is lost too
            sensor.status = 0x8000_0000
            assert until(lambda: ft.faults > 0 and ft.latest().status == 0x8000_0000)
            np.testing.assert_allclose(ft.latest().wrench, WRENCH, atol=1e-6)


def test_nothing_listening_is_a_clear_error():
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    begin = time.monotonic()
    with pytest.raises(SensorError, match=rf"no data from the Net F/T at 127.0.0.1:{port} within 0.3 s"):
        NetFTSensor("127.0.0.1", port, timeout=0.3).open()
    assert time.monotonic() - begin < 2.0


def test_records_from_elsewhere_are_not_taken():
    """The client listens to its sensor only: a stray sender on the network is ignored."""
    with NetFTEmulator(lambda: WRENCH, rate=500.0) as sensor, NetFTSensor(*sensor.address) as ft:
        sensor.drop(10**9)                        # the sensor's records stop arriving
        time.sleep(0.05)
        seen = ft.records
        stray = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stray.sendto(struct.pack("!3I6i", 1, 1, 0, 9, 9, 9, 9, 9, 9), ft.local_address)
        stray.close()
        time.sleep(0.1)
        assert ft.records == seen and ft.garbled == 0
        np.testing.assert_allclose(ft.latest().wrench, WRENCH, atol=1e-6)


def test_serve_sim_serves_the_simulated_sensor_over_rdt():
    """`ftcollect serve-sim --protocol netft`: the real client reads the simulator's F/T
    reading (the tool's weight, the operator's pushes) over UDP."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    exe = str(Path(sys.executable).parent / "ftcollect")
    with subprocess.Popen([exe, "serve-sim", "--protocol", "netft", "--port", "0", "--seconds", "30", "--seed", "3"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as proc:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        m = re.search(r"udp://([\d.]+):(\d+)", line)
        assert m, line
        try:
            with NetFTSensor(m.group(1), int(m.group(2)), timeout=5.0) as ft:
                readings = []
                for _ in range(40):
                    time.sleep(0.05)
                    readings.append(ft.latest().wrench)
                assert ft.garbled == 0 and ft.records > 500
        finally:
            proc.terminate()
            proc.wait(timeout=10)
    w = np.array(readings)
    assert np.all(np.isfinite(w)) and np.abs(w[:, :3]).max() < 200.0
    assert np.ptp(w[:, :3], axis=0).max() > 0.05        # a live sensor: noise and pushes, never a constant
