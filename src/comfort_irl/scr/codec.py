"""The SCR protocol's messages: parse and format them as TORCS's ``scr_server`` does.

The Simulated Car Racing championship (Loiacono, Cardamone, Lanzi: *Simulated Car Racing
Championship: Competition Software Manual*, 2013, arXiv:1304.1672) drives TORCS over UDP with
plain-text messages. Facts taken from the championship's sources (``scr_server.cpp``,
``SimpleParser.cpp``, ``CarControl.cpp``) and TORCS's simulation module:

* **Handshake.** The client sends ``ID(init a1 ... a19)``: an identifier that must begin with
  ``SCR`` (the server compares the first three characters) and the 19 range-finder angles in
  degrees it wants. The server answers ``***identified***``. When the ``init`` group does not
  hold 19 numbers the server falls back to ``-90, -80, ..., 90`` (:data:`TORCS_FALLBACK_ANGLES_DEG`).
* **State.** Each control step the server sends ``(name v1 v2 ...)`` groups in the order of
  :data:`STATE_GROUPS`. Numbers are C++ ``float`` values written by ``ostream <<``: six
  significant digits, ``%g`` style (:func:`format_float`); ``gear`` and ``racePos`` are integers.
  Every server datagram carries a trailing NUL byte (``strlen + 1``).
* **Controls.** The client answers ``(accel a)(brake b)(gear g)(steer s)(clutch c)(focus f)(meta m)``.
  Missing fields take TORCS's defaults (accel 0, brake 0, gear 1, steer 0, clutch 0, focus 0,
  meta 0); ``gear``, ``focus`` and ``meta`` are read as C++ ``int`` (``1.000`` reads as 1);
  ``focus`` outside [-90, 90] becomes 360 (no focus reading). TORCS's simulation then clips
  accel, brake and clutch to [0, 1] and steer to [-1, 1] (``ctrlCheck`` of simuv2); the
  gearbox ignores a gear command outside [-1, 6] (that check is the server's, not the codec's).
* **Seed (our extension).** An init may carry a ``(seed n)`` group after the init group:
  our server then starts the car's episodes from ``numpy.random.default_rng(n)``, as a
  Gymnasium env reset with that seed would. TORCS ignores it (``SimpleParser`` reads only the
  ``init`` group), so a client may always send it.
* **Events.** ``meta 1`` asks for a restart; the server answers ``***restart***`` and waits for
  a new ``init``. At the end of a race it sends ``***shutdown***``.

Where TORCS is lenient this codec is stricter on what it accepts from the network (the brief of
the bridge: a malformed, truncated, oversized or binary datagram is dropped, never applied):
:func:`parse_control` and :func:`parse_init` raise :class:`SCRProtocolError` for anything that
is not a complete, printable message of groups with numeric values, while still applying
TORCS's defaults for fields that are simply absent. Unknown groups are ignored, as TORCS does.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Iterable, Mapping, Sequence

import numpy as np

from ..sim.address import DEFAULT_SCR_PORT
from ..sim.observation import OBS_DIM, SCR_DEFAULT_TRACK_ANGLES_DEG, SENSOR_NAMES

__all__ = [
    "SCRProtocolError",
    "UDP_MSGLEN",
    "DEFAULT_PORT",
    "CLIENT_ID",
    "IDENTIFIED",
    "RESTART",
    "SHUTDOWN",
    "META_RESTART",
    "FOCUS_OFF",
    "NUM_TRACK",
    "NUM_OPPONENTS",
    "NUM_FOCUS",
    "TORCS_FALLBACK_ANGLES_DEG",
    "STATE_GROUPS",
    "CarControl",
    "CarState",
    "InitRequest",
    "format_float",
    "format_init",
    "parse_init",
    "is_init",
    "format_control",
    "parse_control",
    "format_state",
    "parse_state",
    "parse_groups",
    "server_event",
]


class SCRProtocolError(ValueError):
    """A datagram is not a valid SCR message; the message says what is wrong with it."""


UDP_MSGLEN = 1000
"""Receive buffer of ``scr_server`` for client datagrams [bytes]; longer ones are refused here."""
DEFAULT_PORT = DEFAULT_SCR_PORT
"""First UDP port of ``scr_server`` (car i listens on DEFAULT_PORT + i)."""
CLIENT_ID = "SCR"
"""Identifier prefix the server accepts in an init message (``strncmp(line, "SCR", 3)``)."""
IDENTIFIED = "***identified***"
RESTART = "***restart***"
SHUTDOWN = "***shutdown***"
META_RESTART = 1
"""``(meta 1)``: the client asks the server to restart the race."""
FOCUS_OFF = 360
"""Focus direction TORCS stores when the requested one is outside [-90, 90]: no focus reading."""
NUM_TRACK = 19
NUM_OPPONENTS = 36
NUM_FOCUS = 5
NUM_WHEELS = 4
TORCS_FALLBACK_ANGLES_DEG: tuple[float, ...] = tuple(float(-90 + 10 * i) for i in range(NUM_TRACK))
"""Range-finder angles ``scr_server`` uses when an init message carries no 19 valid angles."""

_FLT_MAX = float(np.finfo(np.float32).max)
_SEED_MAX = 2**63 - 1
_INT_MIN, _INT_MAX = -(2**31), 2**31 - 1

STATE_GROUPS: tuple[tuple[str, int, type], ...] = (
    ("angle", 1, float),
    ("curLapTime", 1, float),
    ("damage", 1, float),
    ("distFromStart", 1, float),
    ("distRaced", 1, float),
    ("fuel", 1, float),
    ("gear", 1, int),
    ("lastLapTime", 1, float),
    ("opponents", NUM_OPPONENTS, float),
    ("racePos", 1, int),
    ("rpm", 1, float),
    ("speedX", 1, float),
    ("speedY", 1, float),
    ("speedZ", 1, float),
    ("track", NUM_TRACK, float),
    ("trackPos", 1, float),
    ("wheelSpinVel", NUM_WHEELS, float),
    ("z", 1, float),
    ("focus", NUM_FOCUS, float),
)
"""(name, number of values, type) of the server's state groups, in the order TORCS sends them."""

# A complete decimal number as C++ ``istream >> float`` reads it (no nan/inf: libstdc++ refuses them).
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_NUMBER_RE = re.compile(_NUMBER)
_STATE_NUMBER_RE = re.compile(rf"(?:{_NUMBER}|[+-]?(?:nan|inf|infinity))", re.IGNORECASE)
_INT_PREFIX_RE = re.compile(r"[+-]?\d+")
_TAG_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_GROUP_RE = re.compile(r"\(([^()]*)\)")
# printable ASCII plus blanks; anything else (a NUL inside, bytes >= 0x80, control codes) is binary
_TEXT_RE = re.compile(r"[\x20-\x7e\t\r\n]*")


def format_float(value: float) -> str:
    """``value`` as TORCS writes a C++ ``float`` with ``ostream <<``: rounded to float32, then
    six significant digits in ``%g`` style (``0.1`` → ``"0.1"``, ``8.44955e-05``, ``-0``)."""
    v = float(np.float32(value))
    if math.isnan(v):
        return "nan"
    return "%g" % v


def _decode(data: bytes | str, what: str) -> str:
    """The text of a datagram: size-checked, trailing NULs/blanks removed, printable ASCII only."""
    if isinstance(data, str):
        raw = data.encode("utf-8", errors="surrogateescape")
    else:
        raw = bytes(data)
    if len(raw) > UDP_MSGLEN:
        raise SCRProtocolError(f"{what}: oversized datagram, {len(raw)} bytes > {UDP_MSGLEN}")
    raw = raw.rstrip(b"\x00 \t\r\n")
    if not raw:
        raise SCRProtocolError(f"{what}: empty datagram")
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        raise SCRProtocolError(f"{what}: binary datagram (byte {raw[exc.start]:#04x} at {exc.start})") from None
    if not _TEXT_RE.fullmatch(text):
        bad = next(i for i, c in enumerate(text) if not _TEXT_RE.fullmatch(c))
        raise SCRProtocolError(f"{what}: binary datagram (control byte {ord(text[bad]):#04x} at {bad})")
    return text


def parse_groups(text: str, what: str = "message") -> list[tuple[str, list[str]]]:
    """Split ``"(tag v1 v2)(tag2 v)"`` into ``[(tag, [v1, v2]), (tag2, [v])]``.

    Strict: the text must consist only of complete groups (blanks allowed between them), each
    with a tag; an unbalanced, nested or truncated group raises :class:`SCRProtocolError`.
    """
    groups: list[tuple[str, list[str]]] = []
    pos = 0
    n = len(text)
    while True:
        while pos < n and text[pos] in " \t\r\n":
            pos += 1
        if pos >= n:
            break
        m = _GROUP_RE.match(text, pos)
        if m is None:
            if text[pos] != "(":
                raise SCRProtocolError(f"{what}: expected '(' at offset {pos}, got {text[pos:pos + 12]!r}")
            raise SCRProtocolError(f"{what}: unterminated or nested group at offset {pos}: {text[pos:pos + 24]!r}")
        tokens = m.group(1).split()
        if not tokens or not _TAG_RE.fullmatch(tokens[0]):
            raise SCRProtocolError(f"{what}: group at offset {pos} has no valid tag: {m.group(0)[:24]!r}")
        groups.append((tokens[0], tokens[1:]))
        pos = m.end()
    if not groups:
        raise SCRProtocolError(f"{what}: no (tag value) group")
    return groups


def _first_groups(groups: Iterable[tuple[str, list[str]]]) -> dict[str, list[str]]:
    """Tag → values, keeping the first occurrence of a tag (``SimpleParser::parse`` stops there)."""
    out: dict[str, list[str]] = {}
    for tag, values in groups:
        out.setdefault(tag, values)
    return out


def _float_token(tok: str, where: str) -> float:
    if not _NUMBER_RE.fullmatch(tok):
        raise SCRProtocolError(f"{where}: {tok!r} is not a number")
    v = float(tok)
    # C++ stores the largest float on overflow; Python would give inf
    if not math.isfinite(v) or abs(v) > _FLT_MAX:
        v = math.copysign(_FLT_MAX, v)
    return v


def _int_token(tok: str, where: str) -> int:
    """A number token read as C++ ``istream >> int`` reads it: its leading integer digits."""
    _float_token(tok, where)
    m = _INT_PREFIX_RE.match(tok)
    if m is None:  # ".5": C++ extraction fails and stores 0
        return 0
    return min(max(int(m.group(0)), _INT_MIN), _INT_MAX)


# ----------------------------------------------------------------------------- handshake


@dataclasses.dataclass(frozen=True)
class InitRequest:
    """A client's ``ID(init a1 ... a19)``.

    client_id: the identifier before the first group (begins with ``SCR``).
    angles_deg: the 19 range-finder angles [deg] the server will use for this client
      (TORCS's fallback -90..90 step 10 when the message names none).
    fallback: True when the angles are TORCS's fallback, not the client's.
    seed: the ``(seed n)`` extension group (a non-negative integer), None when absent.
    """

    client_id: str
    angles_deg: tuple[float, ...]
    fallback: bool = False
    seed: int | None = None


def format_init(angles_deg: Sequence[float] = SCR_DEFAULT_TRACK_ANGLES_DEG, client_id: str = CLIENT_ID,
                seed: int | None = None) -> bytes:
    """The client's identification, e.g. ``SCR(init -90 -75 ... 90)`` (as the C++ client writes
    it), with ``(seed n)`` appended when ``seed`` is given (our extension; TORCS ignores it)."""
    if len(angles_deg) != NUM_TRACK:
        raise ValueError(f"format_init: expected {NUM_TRACK} range-finder angles, got {len(angles_deg)}")
    if not client_id.startswith(CLIENT_ID) or "(" in client_id or not _TEXT_RE.fullmatch(client_id):
        raise ValueError(f"format_init: client id must start with {CLIENT_ID!r} and hold no '(', got {client_id!r}")
    for a in angles_deg:
        if not math.isfinite(float(a)):
            raise ValueError(f"format_init: angles must be finite, got {a!r}")
    text = client_id + "(init " + " ".join(format_float(a) for a in angles_deg) + ")"
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) <= _SEED_MAX:
            raise ValueError(f"format_init: seed must be an integer in [0, 2**63), got {seed!r}")
        text += f"(seed {int(seed)})"
    return text.encode("ascii")


def is_init(data: bytes | str, id_prefix: str = CLIENT_ID) -> bool:
    """Whether a datagram is meant as an identification (begins with the id prefix, as
    ``scr_server``'s ``strncmp(line, "SCR", 3)``); it may still be malformed."""
    raw = data.encode("utf-8", "surrogateescape") if isinstance(data, str) else bytes(data)
    return raw.startswith(id_prefix.encode("ascii"))


def parse_init(data: bytes | str, id_prefix: str = CLIENT_ID) -> InitRequest:
    """Parse ``ID(init a1 ... a19)``.

    Accepted: ``ID`` alone or ``ID(init)`` (TORCS's fallback angles), or an init group with
    exactly 19 numbers. Raises :class:`SCRProtocolError` when the datagram is not an init
    (wrong prefix), is oversized/binary/truncated, or its init group holds anything but 19
    numbers.
    """
    text = _decode(data, "init")
    if not text.startswith(id_prefix):
        raise SCRProtocolError(f"init: does not begin with {id_prefix!r}: {text[:24]!r}")
    cut = text.find("(")
    client_id = (text if cut < 0 else text[:cut]).strip()
    if any(c.isspace() for c in client_id):
        raise SCRProtocolError(f"init: client id holds blanks: {client_id!r}")
    if cut < 0:
        return InitRequest(client_id, TORCS_FALLBACK_ANGLES_DEG, fallback=True)
    groups = _first_groups(parse_groups(text[cut:], "init"))
    seed = None
    if "seed" in groups:
        toks = groups["seed"]
        if len(toks) != 1 or not toks[0].isdigit() or int(toks[0]) > _SEED_MAX:
            raise SCRProtocolError(f"init: (seed) must hold one integer in [0, 2**63), got {toks!r}")
        seed = int(toks[0])
    values = groups.get("init")
    if not values:
        return InitRequest(client_id, TORCS_FALLBACK_ANGLES_DEG, fallback=True, seed=seed)
    if len(values) != NUM_TRACK:
        raise SCRProtocolError(f"init: expected {NUM_TRACK} range-finder angles, got {len(values)}")
    angles = tuple(_float_token(v, f"init angle {i + 1}") for i, v in enumerate(values))
    return InitRequest(client_id, angles, seed=seed)


# ----------------------------------------------------------------------------- controls


@dataclasses.dataclass(frozen=True)
class CarControl:
    """The client's effectors, with TORCS's defaults for absent fields.

    accel, brake, clutch: pedal positions in [0, 1]; steer: [-1, 1], +1 full left (SCR);
    gear: -1 reverse, 0 neutral, 1..6; focus: direction of the focus sensors [deg] or 360 (off);
    meta: 1 asks for a race restart.
    """

    accel: float = 0.0
    brake: float = 0.0
    gear: int = 1
    steer: float = 0.0
    clutch: float = 0.0
    focus: int = 0
    meta: int = 0

    @property
    def restart(self) -> bool:
        return self.meta == META_RESTART


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


_CONTROL_FLOATS = ("accel", "brake", "steer", "clutch")
_CONTROL_INTS = ("gear", "focus", "meta")


def parse_control(data: bytes | str) -> CarControl:
    """Parse a client's control message the way ``CarControl::fromString`` and TORCS's
    ``ctrlCheck`` treat it: first occurrence of each tag, defaults for absent fields, accel/
    brake/clutch clipped to [0, 1], steer to [-1, 1], focus outside [-90, 90] → 360.

    Raises :class:`SCRProtocolError` for an oversized, binary, truncated or otherwise
    malformed datagram, a known field without a numeric value, or a message with no known
    control field at all.
    """
    text = _decode(data, "control")
    groups = _first_groups(parse_groups(text, "control"))
    known = [t for t in (*_CONTROL_FLOATS, *_CONTROL_INTS) if t in groups]
    if not known:
        raise SCRProtocolError(f"control: no control field in {text[:40]!r}")
    vals: dict[str, float | int] = {}
    for tag in known:
        toks = groups[tag]
        if not toks:
            raise SCRProtocolError(f"control: ({tag}) has no value")
        limit = NUM_FOCUS if tag == "focus" else 1
        if len(toks) > limit:
            raise SCRProtocolError(f"control: ({tag}) has {len(toks)} values, at most {limit} expected")
        for i, tok in enumerate(toks):
            _float_token(tok, f"control {tag}[{i}]")
        vals[tag] = _int_token(toks[0], f"control {tag}") if tag in _CONTROL_INTS else _float_token(toks[0], f"control {tag}")
    ctrl = CarControl(**vals)  # type: ignore[arg-type]
    focus = ctrl.focus if -90 <= ctrl.focus <= 90 else FOCUS_OFF
    return dataclasses.replace(
        ctrl,
        accel=_clip(ctrl.accel, 0.0, 1.0),
        brake=_clip(ctrl.brake, 0.0, 1.0),
        clutch=_clip(ctrl.clutch, 0.0, 1.0),
        steer=_clip(ctrl.steer, -1.0, 1.0),
        focus=focus,
    )


def format_control(ctrl: CarControl, full_precision: bool = True) -> bytes:
    """``(accel a)(brake b)(gear g)(steer s)(clutch c)(focus f)(meta m)``.

    full_precision: write floats with Python's shortest round-trip repr (TORCS reads any
      decimal; the bridge's own client uses this so no precision is lost on the way); False
      writes them as the C++ client does (six significant digits).
    """
    fmt = (lambda v: repr(float(v))) if full_precision else format_float
    parts = [
        f"(accel {fmt(ctrl.accel)})",
        f"(brake {fmt(ctrl.brake)})",
        f"(gear {int(ctrl.gear)})",
        f"(steer {fmt(ctrl.steer)})",
        f"(clutch {fmt(ctrl.clutch)})",
        f"(focus {int(ctrl.focus)})",
        f"(meta {int(ctrl.meta)})",
    ]
    return "".join(parts).encode("ascii")


# ----------------------------------------------------------------------------- state


def _tuple_field(n: int, fill: float) -> object:
    return dataclasses.field(default_factory=lambda: (fill,) * n)


@dataclasses.dataclass(frozen=True)
class CarState:
    """The server's sensor groups (SCR units, as the manual's Table of sensors).

    angle [rad], curLapTime [s], damage [points], distFromStart [m], distRaced [m], fuel [l],
    gear {-1..6}, lastLapTime [s], opponents 36 × [m] (200: none), racePos, rpm, speedX/Y/Z
    [km/h], track 19 × [m] (-1 off track), trackPos [-1..1, +1 left edge], wheelSpinVel 4 ×
    [rad/s], z [m], focus 5 × [m] (-1: no reading).
    """

    angle: float = 0.0
    curLapTime: float = 0.0
    damage: float = 0.0
    distFromStart: float = 0.0
    distRaced: float = 0.0
    fuel: float = 0.0
    gear: int = 0
    lastLapTime: float = 0.0
    opponents: tuple[float, ...] = _tuple_field(NUM_OPPONENTS, 200.0)  # type: ignore[assignment]
    racePos: int = 1
    rpm: float = 0.0
    speedX: float = 0.0
    speedY: float = 0.0
    speedZ: float = 0.0
    track: tuple[float, ...] = _tuple_field(NUM_TRACK, 200.0)  # type: ignore[assignment]
    trackPos: float = 0.0
    wheelSpinVel: tuple[float, ...] = _tuple_field(NUM_WHEELS, 0.0)  # type: ignore[assignment]
    z: float = 0.0
    focus: tuple[float, ...] = _tuple_field(NUM_FOCUS, -1.0)  # type: ignore[assignment]
    extra: Mapping[str, tuple[float, ...]] = dataclasses.field(default_factory=dict)
    """Groups a server sent beyond the standard ones (some TORCS forks add their own)."""

    def observation(self) -> np.ndarray:
        """The paper's 31-sensor state (``comfort_irl.sim.observation`` order), float32."""
        obs = np.empty(OBS_DIM, dtype=np.float32)
        obs[0] = self.angle
        obs[1] = self.gear
        obs[2] = self.rpm
        obs[3] = self.speedX
        obs[4] = self.speedY
        obs[5] = self.speedZ
        obs[6:25] = self.track
        obs[25] = self.trackPos
        obs[26:30] = self.wheelSpinVel
        obs[30] = self.z
        return obs

    @classmethod
    def from_observation(cls, obs: Sequence[float], **others: object) -> "CarState":
        """A state whose 31 sensors are ``obs`` (SENSOR_NAMES order) and other groups ``others``."""
        o = np.asarray(obs, dtype=np.float64).reshape(-1)
        if o.shape != (OBS_DIM,):
            raise ValueError(f"CarState.from_observation: expected {OBS_DIM} values, got {o.shape}")
        return cls(
            angle=float(o[0]), gear=int(round(o[1])), rpm=float(o[2]), speedX=float(o[3]),
            speedY=float(o[4]), speedZ=float(o[5]), track=tuple(map(float, o[6:25])),
            trackPos=float(o[25]), wheelSpinVel=tuple(map(float, o[26:30])), z=float(o[30]),
            **others,  # type: ignore[arg-type]
        )


assert SENSOR_NAMES[6] == "track1" and SENSOR_NAMES[25] == "trackPos" and SENSOR_NAMES[30] == "z"


def format_state(state: CarState, nul: bool = True) -> bytes:
    """The server's state message in TORCS's group order and number format.

    nul: append the NUL byte ``scr_server`` sends (``strlen + 1``); clients strip it.
    """
    parts = []
    for name, n, typ in STATE_GROUPS:
        val = getattr(state, name)
        if n == 1:
            parts.append(f"({name} {int(val) if typ is int else format_float(val)})")
        else:
            if len(val) != n:
                raise ValueError(f"format_state: {name} needs {n} values, got {len(val)}")
            parts.append(f"({name} " + " ".join(format_float(v) for v in val) + ")")
    for name, vals in state.extra.items():
        parts.append(f"({name} " + " ".join(format_float(v) for v in vals) + ")")
    text = "".join(parts)
    return text.encode("ascii") + (b"\x00" if nul else b"")


_REQUIRED_STATE = ("angle", "gear", "rpm", "speedX", "speedY", "speedZ", "track", "trackPos", "wheelSpinVel", "z")


def parse_state(data: bytes | str) -> CarState:
    """Parse a server's state message (any group order; extra groups kept in ``extra``).

    The groups behind the 31-sensor state (angle, gear, rpm, speedX/Y/Z, track, trackPos,
    wheelSpinVel, z) are required; the others default as in :class:`CarState`. ``track``
    must hold 19 values, ``wheelSpinVel`` 4. Raises :class:`SCRProtocolError` otherwise.
    The size limit of client datagrams does not apply (servers with vision send more).
    """
    raw = data.encode("utf-8", "surrogateescape") if isinstance(data, str) else bytes(data)
    raw = raw.rstrip(b"\x00 \t\r\n")
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        raise SCRProtocolError(f"state: binary datagram (byte {raw[exc.start]:#04x} at {exc.start})") from None
    if not text:
        raise SCRProtocolError("state: empty datagram")
    groups = _first_groups(parse_groups(text, "state"))
    missing = [g for g in _REQUIRED_STATE if g not in groups]
    if missing:
        raise SCRProtocolError(f"state: missing group(s) {', '.join(missing)}")
    spec = {name: (n, typ) for name, n, typ in STATE_GROUPS}
    kwargs: dict[str, object] = {}
    extra: dict[str, tuple[float, ...]] = {}
    for tag, toks in groups.items():
        for i, tok in enumerate(toks):
            if not _STATE_NUMBER_RE.fullmatch(tok):
                raise SCRProtocolError(f"state: {tag}[{i}] = {tok!r} is not a number")
        if tag not in spec:
            extra[tag] = tuple(float(t) for t in toks)
            continue
        n, typ = spec[tag]
        if len(toks) != n and not (tag in ("opponents", "focus") and toks):
            raise SCRProtocolError(f"state: ({tag}) has {len(toks)} values, expected {n}")
        if n == 1:
            kwargs[tag] = int(float(toks[0])) if typ is int else float(toks[0])
        else:
            kwargs[tag] = tuple(float(t) for t in toks)
    return CarState(extra=extra, **kwargs)  # type: ignore[arg-type]


def server_event(data: bytes | str) -> str | None:
    """``"identified"``, ``"restart"`` or ``"shutdown"`` for the server's special messages
    (NUL/blank-stripped text equal to ``***identified***`` etc.), else None (a state)."""
    raw = data.encode("utf-8", "surrogateescape") if isinstance(data, str) else bytes(data)
    raw = raw.strip(b"\x00 \t\r\n")
    if raw == IDENTIFIED.encode():
        return "identified"
    if raw == RESTART.encode():
        return "restart"
    if raw == SHUTDOWN.encode():
        return "shutdown"
    return None
