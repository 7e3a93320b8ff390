"""``UdpPeer``: a block whose outputs come from another process over UDP (an external controller).

At each communication step ``update(t_n, u)`` sends the block's inputs to the peer and waits, at most
``timeout_us`` microseconds, for the reply holding its outputs for the next step; ``output(t)``
returns the outputs last received (no direct feedthrough, like the paper's controller: u(t_n) is
computed before y(t_n) is known).  Before the first step a hello packet asks for the outputs at
t_0.  So the peer sees the calls of an in-process block in the same order -- output(t_0),
update(t_0, y_0), output(t_1), ... -- and, with the same law, a run gives the same signals bit
for bit (``python -m cosim.peer``, ``scenarios/paper_fig5_udp.toml``).

Packet (both directions, little-endian): ``int64 step, float64 t, uint32 count, count x float64``.
The block sends step n (its n-th update, -1 for the hello) with t and its inputs; the peer replies
with the same step, the time of the outputs and the outputs.  A reply for another step (late, or
a duplicate) is dropped and counted in ``late``; no reply within the timeout is counted in
``missed`` and, by ``on_timeout``, either holds the last outputs (``"hold"``) or fails the run
(``"fail"``).  Both counters are recordable signals (``ctrl.missed``, ``ctrl.late``).
"""

from __future__ import annotations

import socket
import struct
import time

import numpy as np

from cosim.engine.errors import SimulationError, UserError

#: the packet header: step, t, number of values (little-endian, no padding)
HEADER = struct.Struct("<qdI")
HELLO = -1
ON_TIMEOUT = ("hold", "fail")


def pack(step: int, t: float, values) -> bytes:
    """A packet: header, then the values as little-endian float64.

    Parameters
    ----------
    step : int
        The step index (-1: the hello).
    t : float
        The time (s).
    values : sequence of float
        The values.
    """
    vals = tuple(float(v) for v in values)
    return HEADER.pack(step, t, len(vals)) + struct.pack(f"<{len(vals)}d", *vals)


def unpack(data: bytes) -> tuple[int, float, tuple[float, ...]]:
    """``(step, t, values)`` of a packet; ValueError if it is not one.

    Parameters
    ----------
    data : bytes
        The datagram received.
    """
    if len(data) < HEADER.size:
        raise ValueError(f"a packet of {len(data)} bytes is shorter than its header")
    step, t, n = HEADER.unpack_from(data)
    if len(data) != HEADER.size + 8 * n:
        raise ValueError(f"a packet of {len(data)} bytes does not hold {n} values")
    return step, t, struct.unpack_from(f"<{n}d", data, HEADER.size)


def parse_address(address: str, where: str) -> tuple[str, int]:
    """``"host:port"`` -> (host, port), checked.

    Parameters
    ----------
    address : str
        ``"host:port"``.
    where : str
        The component, for the message.
    """
    host, sep, port = str(address).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UserError(f"{where}: parameter 'address': expected \"host:port\" (e.g. \"127.0.0.1:50000\"), "
                        f"got {address!r}.")
    return host, int(port)


class UdpPeer:
    """An external component over UDP (module docstring).

    Parameters
    ----------
    address : str
        The peer's ``"host:port"``.
    inputs : list of str
        The block's input ports (sent to the peer), default ``["y"]``.
    outputs : list of str
        The block's output ports (the peer's reply), default ``["u"]``.
    timeout_us : float
        How long to wait for each reply, in microseconds.
    on_timeout : str
        ``"hold"`` (keep the last outputs, count it) or ``"fail"`` (the run fails, rows kept).
    """

    feedthrough: dict[str, tuple[str, ...]] = {}
    signal_names = ("missed", "late")

    def __init__(self, address: str, inputs=("y",), outputs=("u",), timeout_us: float = 100000.0,
                 on_timeout: str = "hold") -> None:
        where = "block UdpPeer"
        if on_timeout not in ON_TIMEOUT:
            raise UserError(f"{where}: parameter 'on_timeout': must be \"hold\" or \"fail\", "
                            f"got {on_timeout!r}.")
        if not (float(timeout_us) > 0):
            raise UserError(f"{where}: parameter 'timeout_us': must be > 0 microseconds, got {timeout_us!r}.")
        self.address = parse_address(address, where)
        self.inputs, self.outputs = tuple(inputs), tuple(outputs)
        self.timeout = float(timeout_us) * 1e-6
        self.on_timeout = on_timeout
        self.y = [0.0] * len(self.outputs)
        self.n = 0
        self.started = False
        self.signal_values = np.zeros(2)   # missed, late (recordable)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(self.address)

    def output(self, t: float, u) -> tuple[float, ...]:
        """The outputs last received (at the first call: asked for with the hello packet).

        Parameters
        ----------
        t : float
            The communication point (s).
        u : sequence of float
            The inputs (not used: no direct feedthrough).
        """
        if not self.started:
            self.started = True
            self._exchange(HELLO, t, [0.0] * len(self.inputs))
        return tuple(self.y)

    def update(self, t: float, u) -> None:
        """Send step n's inputs; wait for the outputs of step n + 1.

        Parameters
        ----------
        t : float
            The communication point t_n (s).
        u : sequence of float
            The inputs at t_n.
        """
        self._exchange(self.n, t, u)
        self.n += 1

    def _exchange(self, step: int, t: float, values) -> None:
        try:
            self.sock.send(pack(step, t, values))
        except ConnectionRefusedError:   # an earlier packet found the port closed: send again
            self.sock.send(pack(step, t, values))
        deadline = time.monotonic() + self.timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self.sock.settimeout(left)
            try:
                got, _, vals = unpack(self.sock.recv(65536))
            except TimeoutError:
                break
            except ConnectionRefusedError:   # the peer's port is closed (ICMP): as good as no reply
                break
            except ValueError:
                self.signal_values[1] += 1
                continue
            if got == step and len(vals) == len(self.outputs):
                self.y = list(vals)
                return
            self.signal_values[1] += 1   # a late reply (an earlier step) or a stray packet
        self.signal_values[0] += 1
        if self.on_timeout == "fail":
            host, port = self.address
            raise SimulationError(f"UdpPeer: no reply from {host}:{port} for step {step} (t = {t:.9g} s) "
                                  f"within {self.timeout * 1e6:g} us (on_timeout = \"fail\")")
