"""NetFTEmulator: an ATI Net F/T on a UDP port, answering RDT requests (protocol.py) with
records of a wrench source at the sensor's rate, so that the real client and protocol run
end to end over loopback. Faults a lab meets can be injected: truncated datagrams
(`garble`), records lost on the way (`drop`: the RDT sequence still advances) and a status
word (`status`).
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

import numpy as np

from ftcollect.errors import SensorError
from ftcollect.hardware.netft.protocol import Calibration, RdtCommand, RdtRecord, decode_request


class NetFTEmulator:
    """Serve `source()` (a (6,) wrench, N and Nm) as a Net F/T at `rate` Hz on host:port
    (port 0: any free one; see `address`). Use as a context manager."""

    def __init__(self, source: Callable[[], np.ndarray], *, rate: float = 1000.0,
                 calibration: Calibration = Calibration(), host: str = "127.0.0.1", port: int = 0) -> None:
        self.source, self.rate, self.calibration = source, rate, calibration
        self.status = 0
        self.requests: list[tuple[RdtCommand, int]] = []     # what clients asked, in order
        self._garble = self._drop = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.settimeout(0.0005)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="netft-emulator", daemon=True)

    @property
    def address(self) -> tuple[str, int]:
        host, port = self._sock.getsockname()[:2]
        return host, port

    def __enter__(self) -> NetFTEmulator:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def garble(self, n: int = 1) -> None:
        """The next n records go out one byte short."""
        self._garble += n

    def drop(self, n: int = 1) -> None:
        """The next n records are lost on the way (their RDT sequence numbers are used)."""
        self._drop += n

    def _serve(self) -> None:
        client: tuple[str, int] | None = None
        left = 0                                   # records still to send (-1: without end)
        rdt = ft = 0
        period = 1.0 / self.rate
        due = time.monotonic()
        while not self._stop.is_set():
            try:
                data, sender = self._sock.recvfrom(64)
            except TimeoutError:
                pass
            else:
                try:
                    command, count = decode_request(data)
                except SensorError:
                    continue                       # a real sensor ignores what it cannot parse
                self.requests.append((command, count))
                if command in (RdtCommand.STREAM, RdtCommand.BUFFERED):
                    client, left, due = sender, count or -1, time.monotonic()
                elif command == RdtCommand.STOP:
                    client, left = None, 0
            now = time.monotonic()
            if now - due > 0.1:                    # stalled (a loaded machine): go on from now, no burst
                due = now
            while now >= due:
                ft += 1                            # the sensor samples whether or not it streams
                due += period
                if client is None or left == 0:
                    continue
                rdt += 1
                left -= left > 0
                if self._drop:
                    self._drop -= 1
                    continue
                packet = RdtRecord(rdt, ft, self.status, self.calibration.counts(self.source())).encode()
                if self._garble:
                    self._garble -= 1
                    packet = packet[:-1]
                self._sock.sendto(packet, client)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self._sock.close()
