"""The hand bridge: newline-delimited JSON over UDP or TCP (schema ``vtbench.hand`` v1).

A bridge is whatever feeds the recorder the ReFlex hand's state: a ten-line ROS node
subscribed to ``reflex_msgs/Hand`` (see ``docs/recording.md``), the hand's own driver, or the
synthetic rig's replay (:mod:`vtbench.record.live_sim`). The recorder is the server: it binds
``udp://HOST:PORT`` (one or more JSON lines per datagram) or listens on ``tcp://HOST:PORT``
(one JSON object per line). Commands (``close``/``open``) go back to the bridge on the same
socket: to the address the last hand datagram came from (UDP) or down every connected
TCP stream.

Hand message (one JSON object, keys in any order)::

    {"schema": "vtbench.hand", "v": 1, "seq": 17, "t_ns": 1234567890,
     "finger": [{"proximal": 0.1, "distal_approx": 0.0,
                 "pressure": [9 numbers], "contact": [9 booleans]}, x 3],
     "motor": [{"joint_angle": 0.1, "raw_angle": 0.2, "velocity": 0.0, "load": 0.0,
                "voltage": 12.0, "temperature": 30, "error_state": ""}, x 4],
     "palm_pressure": [11 numbers],
     "palm_contact": [11 booleans]}          # optional; else pressure > contact threshold

``finger`` is ordered pointer (f1), middle (f2), thumb (f3); ``motor`` is f1, f2, f3, preshape
(as ``reflex_msgs/Hand``); the preshape joint angle is ``motor[3].joint_angle`` unless a
top-level ``"preshape"`` number is given. Only ``joint_angle`` is required in a motor. ``t_ns``
is the sender's clock (integer nanoseconds); the recorder stamps every sample on its own
monotonic clock at arrival (the clock shared with the camera) and keeps the sender's time
only for latency statistics. ``seq`` (optional, increasing) lets the recorder count lost
datagrams.

Command message (recorder -> bridge)::

    {"schema": "vtbench.command", "v": 1, "seq": 0, "t_ns": 1234, "command": "close"}

Every message that fails validation is counted by reason (:class:`BridgeStats`) and skipped;
the bridge never stops because of bad input.
"""

from __future__ import annotations

import json
import math
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, TypeVar
from urllib.parse import urlparse

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.io.trial import N_FINGER_SENSORS, N_FINGERS, N_PALM_SENSORS, N_SENSORS

T = TypeVar("T")

HAND_SCHEMA = "vtbench.hand"
COMMAND_SCHEMA = "vtbench.command"
BRIDGE_VERSION = 1
N_MOTORS = 4
COMMANDS = ("close", "open")
MOTOR_FIELDS = ("joint_angle", "raw_angle", "velocity", "load", "voltage", "temperature")
BAD_REASONS = ("malformed_json", "not_an_object", "wrong_schema", "missing_field", "wrong_length",
               "bad_type", "non_finite", "too_long")
MAX_LINE_BYTES = 65536


class BadMessage(ValueError):
    """A bridge message that fails validation; ``reason`` is one of :data:`BAD_REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class HandSample:
    """One validated hand message. Shapes: proximal/distal (3,) rad, pressure/contact (38,)
    in :data:`vtbench.io.trial.SENSOR_NAMES` order, motors (4, 6) in :data:`MOTOR_FIELDS`
    order (NaN where the sender left a field out)."""

    recv_ns: int  # recorder's monotonic clock at arrival
    sender_t_ns: int | None
    seq: int | None
    preshape: float
    proximal: NDArray[np.float64]
    distal: NDArray[np.float64]
    pressure: NDArray[np.float64]
    contact: NDArray[np.bool_]
    motors: NDArray[np.float64]


@dataclass
class BridgeStats:
    """Counters of a running bridge (read by the recorder's status line)."""

    received: int = 0
    accepted: int = 0
    bad: dict[str, int] = field(default_factory=lambda: {r: 0 for r in BAD_REASONS})
    last_bad: str = ""
    seq_gaps: int = 0  # messages missing according to the sender's seq numbers
    commands_sent: int = 0
    commands_unsent: int = 0  # no bridge connected yet to send a command to
    overflow: int = 0  # accepted samples dropped because the recorder fell behind

    @property
    def n_bad(self) -> int:
        return sum(self.bad.values())

    def to_json(self) -> dict[str, Any]:
        return {"received": self.received, "accepted": self.accepted, "bad": dict(self.bad),
                "n_bad": self.n_bad, "last_bad": self.last_bad, "seq_gaps": self.seq_gaps,
                "commands_sent": self.commands_sent, "commands_unsent": self.commands_unsent,
                "overflow": self.overflow}


# --------------------------------------------------------------------------------------------
# schema
# --------------------------------------------------------------------------------------------


def _num(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise BadMessage("bad_type", f"{what} must be a number, got {v!r}"[:200])
    x = float(v)
    if not math.isfinite(x):
        raise BadMessage("non_finite", f"{what} is {v!r}")
    return x


def _nums(v: Any, n: int, what: str) -> list[float]:
    if not isinstance(v, list):
        raise BadMessage("bad_type", f"{what} must be a list of {n} numbers")
    if len(v) != n:
        raise BadMessage("wrong_length", f"{what} has {len(v)} values, expected {n}")
    return [_num(x, f"{what}[{i}]") for i, x in enumerate(v)]


def _bools(v: Any, n: int, what: str) -> list[bool]:
    if not isinstance(v, list):
        raise BadMessage("bad_type", f"{what} must be a list of {n} booleans")
    if len(v) != n:
        raise BadMessage("wrong_length", f"{what} has {len(v)} values, expected {n}")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or x in (0, 1):
            out.append(bool(x))
        else:
            raise BadMessage("bad_type", f"{what}[{i}] must be true/false or 0/1, got {x!r}"[:200])
    return out


def _get(d: dict[str, Any], key: str, what: str) -> Any:
    if key not in d:
        raise BadMessage("missing_field", f"{what}{key!r} is missing")
    return d[key]


def parse_hand_message(line: str | bytes, recv_ns: int, contact_threshold: float = 20.0) -> HandSample:
    """Validate one JSON line of schema ``vtbench.hand`` v1; raises :class:`BadMessage`."""
    if len(line) > MAX_LINE_BYTES:
        raise BadMessage("too_long", f"line of {len(line)} bytes")
    try:
        d = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise BadMessage("malformed_json", str(e)[:200]) from None
    if not isinstance(d, dict):
        raise BadMessage("not_an_object", f"expected a JSON object, got {type(d).__name__}")
    if d.get("schema", HAND_SCHEMA) != HAND_SCHEMA or d.get("v", BRIDGE_VERSION) != BRIDGE_VERSION:
        raise BadMessage("wrong_schema", f"schema {d.get('schema')!r} v{d.get('v')!r}, expected {HAND_SCHEMA!r} v{BRIDGE_VERSION}")
    fingers = _get(d, "finger", "")
    if not isinstance(fingers, list):
        raise BadMessage("bad_type", "'finger' must be a list of 3 objects")
    if len(fingers) != N_FINGERS:
        raise BadMessage("wrong_length", f"'finger' has {len(fingers)} entries, expected {N_FINGERS}")
    prox, dist, pres, cont = [], [], [], []
    for k, f in enumerate(fingers):
        w = f"finger[{k}]."
        if not isinstance(f, dict):
            raise BadMessage("bad_type", f"finger[{k}] must be an object")
        prox.append(_num(_get(f, "proximal", w), w + "proximal"))
        dist.append(_num(_get(f, "distal_approx", w), w + "distal_approx"))
        pres += _nums(_get(f, "pressure", w), N_FINGER_SENSORS, w + "pressure")
        cont += _bools(_get(f, "contact", w), N_FINGER_SENSORS, w + "contact")
    motors_in = _get(d, "motor", "")
    if not isinstance(motors_in, list):
        raise BadMessage("bad_type", "'motor' must be a list of 4 objects")
    if len(motors_in) != N_MOTORS:
        raise BadMessage("wrong_length", f"'motor' has {len(motors_in)} entries, expected {N_MOTORS}")
    motors = np.full((N_MOTORS, len(MOTOR_FIELDS)), np.nan)
    for m, mo in enumerate(motors_in):
        if not isinstance(mo, dict):
            raise BadMessage("bad_type", f"motor[{m}] must be an object")
        _get(mo, "joint_angle", f"motor[{m}].")
        for j, name in enumerate(MOTOR_FIELDS):
            if name in mo:
                motors[m, j] = _num(mo[name], f"motor[{m}].{name}")
    palm = _nums(_get(d, "palm_pressure", ""), N_PALM_SENSORS, "palm_pressure")
    if "palm_contact" in d:
        palm_c = _bools(d["palm_contact"], N_PALM_SENSORS, "palm_contact")
    else:
        palm_c = [p > contact_threshold for p in palm]
    preshape = _num(d["preshape"], "preshape") if "preshape" in d else float(motors[3, 0])
    t = d.get("t_ns")
    if t is not None and (isinstance(t, bool) or not isinstance(t, int)):
        raise BadMessage("bad_type", f"t_ns must be integer nanoseconds, got {t!r}"[:200])
    seq = d.get("seq")
    if seq is not None and (isinstance(seq, bool) or not isinstance(seq, int)):
        raise BadMessage("bad_type", f"seq must be an integer, got {seq!r}"[:200])
    return HandSample(
        recv_ns=int(recv_ns), sender_t_ns=t, seq=seq, preshape=preshape,
        proximal=np.array(prox), distal=np.array(dist),
        pressure=np.array(pres + palm), contact=np.array(cont + palm_c, dtype=bool), motors=motors,
    )


def hand_message(
    proximal: Any, distal: Any, pressure: Any, contact: Any, *, preshape: float = 0.0,
    t_ns: int | None = None, seq: int | None = None, motors: NDArray[np.float64] | None = None,
) -> dict[str, Any]:
    """Build a schema-v1 hand message from arrays: proximal/distal (3,), pressure/contact (38,)
    in SENSOR_NAMES order; ``motors`` (4, 6) optional (joint angles default to the finger
    proximal + distal and the preshape)."""
    pressure = np.asarray(pressure, dtype=float).ravel()
    contact = np.asarray(contact, dtype=bool).ravel()
    if pressure.shape != (N_SENSORS,) or contact.shape != (N_SENSORS,):
        raise VtbenchError(f"hand message needs {N_SENSORS} pressures and contacts")
    fingers = []
    for k in range(N_FINGERS):
        s = slice(k * N_FINGER_SENSORS, (k + 1) * N_FINGER_SENSORS)
        fingers.append({"proximal": float(proximal[k]), "distal_approx": float(distal[k]),
                        "pressure": pressure[s].tolist(), "contact": contact[s].tolist()})
    if motors is None:
        joint = [float(proximal[k]) + float(distal[k]) for k in range(3)] + [float(preshape)]
        mot = [{"joint_angle": j} for j in joint]
    else:
        mot = [{n: float(motors[m, j]) for j, n in enumerate(MOTOR_FIELDS) if np.isfinite(motors[m, j])}
               for m in range(N_MOTORS)]
    msg: dict[str, Any] = {"schema": HAND_SCHEMA, "v": BRIDGE_VERSION}
    if seq is not None:
        msg["seq"] = int(seq)
    msg["t_ns"] = int(time.monotonic_ns() if t_ns is None else t_ns)
    msg.update({"preshape": float(preshape), "finger": fingers, "motor": mot,
                "palm_pressure": pressure[27:].tolist(), "palm_contact": contact[27:].tolist()})
    return msg


def command_message(command: str, seq: int, t_ns: int) -> bytes:
    if command not in COMMANDS:
        raise VtbenchError(f"unknown hand command {command!r}; known: {', '.join(COMMANDS)}")
    return (json.dumps({"schema": COMMAND_SCHEMA, "v": BRIDGE_VERSION, "seq": seq, "t_ns": t_ns,
                        "command": command}) + "\n").encode()


def parse_command(line: bytes | str) -> str | None:
    """The command of a ``vtbench.command`` line, or None if it is not a valid one."""
    try:
        d = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    if not isinstance(d, dict) or d.get("schema") != COMMAND_SCHEMA or d.get("command") not in COMMANDS:
        return None
    return str(d["command"])


def parse_url(url: str) -> tuple[str, str, int]:
    """``udp://HOST:PORT`` or ``tcp://HOST:PORT`` -> (scheme, host, port)."""
    u = urlparse(url)
    try:
        port = u.port
    except ValueError:  # out of range or not a number
        raise VtbenchError(f"hand bridge address {url!r}: the port must be an integer 0..65535") from None
    if u.scheme not in ("udp", "tcp") or not u.hostname or port is None:
        raise VtbenchError(f"hand bridge address {url!r} must look like udp://127.0.0.1:5005 or tcp://0.0.0.0:5005")
    return u.scheme, u.hostname, port


# --------------------------------------------------------------------------------------------
# receiver (runs in the recorder)
# --------------------------------------------------------------------------------------------


class HandBridge:
    """Receives hand messages on ``url`` in a background thread.

    ``samples`` is a queue of :class:`HandSample` (stamped with ``time.monotonic_ns()`` on
    arrival), unless ``on_sample`` is set: then each accepted sample is handed to it at once,
    in the receiving thread, instead (the recorder writes it there, with no queue between the
    socket and the file); ``stats`` counts everything. :meth:`send_command` sends ``close``/``open``.
    Use as a context manager or call :meth:`start`/:meth:`stop`.
    """

    def __init__(self, url: str, *, contact_threshold: float = 20.0, max_queue: int = 100000) -> None:
        self.url = url
        self.scheme, self.host, self.port = parse_url(url)
        self.contact_threshold = contact_threshold
        self.samples: queue.Queue[HandSample] = queue.Queue(max_queue)
        self.on_sample: Callable[[HandSample], None] | None = None
        self.stats = BridgeStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._peer: tuple[str, int] | None = None
        self._clients: list[socket.socket] = []
        self._last_seq: int | None = None
        self._cmd_seq = 0
        self.bad_log: list[str] = []  # the first bad messages, for the report
        try:
            if self.scheme == "udp":
                self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            else:
                self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind((self.host, self.port))
            if self.scheme == "tcp":
                self._sock.listen(4)
        except OSError as e:
            raise VtbenchError(f"cannot listen for the hand bridge on {url}: {e.strerror or e}"
                               " (port in use? pick another --hand port)") from None
        self._sock.settimeout(0.1)
        self.port = self._sock.getsockname()[1]  # resolves port 0

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> HandBridge:
        target = self._udp_loop if self.scheme == "udp" else self._tcp_accept_loop
        t = threading.Thread(target=target, name="hand-bridge", daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def stop(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        for t in list(self._threads):
            t.join(timeout=1.0)
        for c in self._clients:
            try:
                c.close()
            except OSError:
                pass
        self._sock.close()

    def __enter__(self) -> HandBridge:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- receiving -----------------------------------------------------------------------------
    def _handle_line(self, line: bytes) -> None:
        line = line.strip()
        if not line:
            return
        now = time.monotonic_ns()
        with self._lock:
            self.stats.received += 1
            try:
                s = parse_hand_message(line, now, self.contact_threshold)
            except BadMessage as e:
                self.stats.bad[e.reason] += 1
                self.stats.last_bad = str(e)
                if len(self.bad_log) < 20:
                    self.bad_log.append(str(e))
                return
            self.stats.accepted += 1
            if s.seq is not None:
                if self._last_seq is not None and s.seq > self._last_seq + 1:
                    self.stats.seq_gaps += s.seq - self._last_seq - 1
                self._last_seq = s.seq
        if self.on_sample is not None:
            self.on_sample(s)
            return
        try:
            self.samples.put_nowait(s)
        except queue.Full:
            with self._lock:
                self.stats.overflow += 1

    def _until_stopped(self, call: Callable[[], T]) -> Iterator[T]:
        """The results of ``call()`` (a blocking socket call with a time-out) until the bridge
        stops; time-outs and socket errors are retried."""
        while not self._stop.is_set():
            try:
                yield call()
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return

    def _udp_loop(self) -> None:
        for data, addr in self._until_stopped(lambda: self._sock.recvfrom(65535)):
            self._peer = addr
            for line in data.split(b"\n"):
                self._handle_line(line)

    def _tcp_accept_loop(self) -> None:
        for conn, _ in self._until_stopped(self._sock.accept):
            conn.settimeout(0.1)
            self._clients.append(conn)
            t = threading.Thread(target=self._tcp_client_loop, args=(conn,), name="hand-bridge-tcp", daemon=True)
            t.start()
            self._threads.append(t)

    def _tcp_client_loop(self, conn: socket.socket) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                data = conn.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            if not data:
                break
            buf += data
            *lines, buf = buf.split(b"\n")
            for line in lines:
                self._handle_line(line)
            if len(buf) > MAX_LINE_BYTES:
                self._handle_line(buf)  # counted as too_long
                buf = b""
        if conn in self._clients:
            self._clients.remove(conn)

    # -- commands --------------------------------------------------------------------------------
    def send_command(self, command: str) -> bool:
        """Send ``close`` or ``open`` to the bridge; False (and counted) if no bridge has
        connected yet."""
        data = command_message(command, self._cmd_seq, time.monotonic_ns())
        self._cmd_seq += 1
        sent = False
        if self.scheme == "udp":
            if self._peer is not None:
                try:
                    self._sock.sendto(data, self._peer)
                    sent = True
                except OSError:
                    sent = False
        else:
            for c in list(self._clients):
                try:
                    c.sendall(data)
                    sent = True
                except OSError:
                    pass
        with self._lock:
            if sent:
                self.stats.commands_sent += 1
            else:
                self.stats.commands_unsent += 1
        return sent

    def snapshot(self) -> BridgeStats:
        with self._lock:
            return BridgeStats(self.stats.received, self.stats.accepted, dict(self.stats.bad),
                               self.stats.last_bad, self.stats.seq_gaps, self.stats.commands_sent,
                               self.stats.commands_unsent, self.stats.overflow)


# --------------------------------------------------------------------------------------------
# sender (the bridge side; used by the synthetic rig's replay and by tests)
# --------------------------------------------------------------------------------------------


class BridgeSender:
    """The bridge side: sends JSON lines to a recorder at ``url`` and collects the commands it
    sends back (``commands``: list of (monotonic ns, command))."""

    def __init__(self, url: str) -> None:
        self.scheme, self.host, self.port = parse_url(url)
        self.commands: list[tuple[int, str]] = []
        self._stop = threading.Event()
        if self.scheme == "udp":
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.bind(("0.0.0.0" if self.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
        else:
            self._sock = socket.create_connection((self.host, self.port), timeout=5.0)
        self._sock.settimeout(0.1)
        self._thread = threading.Thread(target=self._listen, name="bridge-sender-commands", daemon=True)
        self._thread.start()

    def send(self, msg: dict[str, Any]) -> None:
        self.send_raw((json.dumps(msg) + "\n").encode())

    def send_raw(self, data: bytes) -> None:
        """Send bytes as they are (tests use this for malformed input)."""
        try:
            if self.scheme == "udp":
                self._sock.sendto(data, (self.host, self.port))
            else:
                self._sock.sendall(data)
        except OSError:
            pass  # recorder not there (yet): a bridge keeps sending

    def _listen(self) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                time.sleep(0.05)
                continue
            if not data and self.scheme == "tcp":
                return
            buf += data
            *lines, buf = buf.split(b"\n")
            for line in lines:
                c = parse_command(line)
                if c is not None:
                    self.commands.append((time.monotonic_ns(), c))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._sock.close()

    def __enter__(self) -> BridgeSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
