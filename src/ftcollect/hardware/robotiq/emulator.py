"""FT300Emulator: a Robotiq FT 300 on a pseudo-terminal, so that the real client opens a
real serial port (`port`) and the protocol (protocol.py) runs end to end. It answers the
Modbus request that starts the stream with its echo, streams frames of a wrench source at
100 Hz, and stops on a run of 0xFF bytes. `corrupt(n)` damages the next n frames' CRC.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Callable

import numpy as np

from ftcollect.errors import SensorError
from ftcollect.hardware.robotiq.protocol import SLAVE, STREAM_REGISTER, STREAM_VALUE, encode_frame, parse_write_register


class FT300Emulator:
    def __init__(self, source: Callable[[], np.ndarray], *, rate: float = 100.0) -> None:
        self.source, self.rate = source, rate
        self._master, slave = os.openpty()
        tty.setraw(slave)
        self.port = os.ttyname(slave)
        self._slave = slave                     # kept open: the pty lives while the emulator does
        self.streaming = False
        self.starts = self.stops = 0
        self._corrupt = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="ft300-emulator", daemon=True)

    def __enter__(self) -> FT300Emulator:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def corrupt(self, n: int = 1) -> None:
        self._corrupt += n

    def _serve(self) -> None:
        pending = bytearray()
        period = 1.0 / self.rate
        due = time.monotonic()
        ff_run = 0
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.002)
            if ready:
                try:
                    pending += os.read(self._master, 256)
                except OSError:
                    return
                if self.streaming:
                    ff_run = ff_run + len(pending) if set(pending) == {0xFF} else 0
                    if ff_run >= 20:            # the stop run
                        self.streaming, ff_run = False, 0
                        self.stops += 1
                    pending.clear()
                while len(pending) >= 8 and not self.streaming:
                    try:
                        slave, register, value = parse_write_register(bytes(pending[:8]))
                    except SensorError:
                        del pending[:1]
                        continue
                    request = bytes(pending[:8])
                    del pending[:8]
                    if slave == SLAVE:
                        os.write(self._master, request)             # the Modbus echo
                        if register == STREAM_REGISTER and value == STREAM_VALUE:
                            self.streaming, due = True, time.monotonic()
                            self.starts += 1
            now = time.monotonic()
            if now - due > 0.1:
                due = now
            while self.streaming and now >= due:
                due += period
                frame = encode_frame(self.source())
                if self._corrupt:
                    self._corrupt -= 1
                    frame = frame[:-1] + bytes([frame[-1] ^ 0x5A])
                os.write(self._master, frame)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
