"""The key expressions (docs/protocol.md §1): one table of key patterns, and ``Keys``, which
builds and parses them under a run prefix.

Every key is ``[<prefix>/]gsl/<path>``; a pattern's path has ``<id>`` where a per-robot key
names its robot. A robot id is written the one canonical way (``robot_number``), so a key is a
protocol key exactly when it matches one pattern with a canonical id."""

from __future__ import annotations

from dataclasses import dataclass

from swarm.errors import ConfigError

ID_SLOT = "<id>"  # where a per-robot pattern names its robot


def robot_number(token: str) -> int | None:
    """A robot id written the one canonical way (ASCII decimal, no sign, no leading zero, at most
    6 digits), else None: "²" or "٣" pass ``str.isdigit`` and "007" would alias robot 7."""
    if token.isascii() and token.isdigit() and len(token) <= 6 and (token == "0" or token[0] != "0"):
        return int(token)
    return None


@dataclass(frozen=True)
class KeyPattern:
    """One kind of key: ``kind`` names what it carries, ``path`` its levels after ``gsl/``
    (``"robot/<id>/cmd"``; no ``<id>``: a key shared by everyone)."""

    kind: str
    path: str

    @property
    def parts(self) -> tuple[str, ...]:
        return tuple(self.path.split("/"))

    @property
    def per_robot(self) -> bool:
        return ID_SLOT in self.parts

    def levels(self, rid: int | str | None = None) -> list[object]:
        """The levels of the key (after ``gsl``), with ``rid`` in the robot's place."""
        return [rid if p == ID_SLOT else p for p in self.parts]

    def match(self, levels: list[str]) -> tuple[bool, int | None]:
        """(whether ``levels`` — after ``gsl`` — are a key of this pattern, the robot it names)."""
        parts = self.parts
        if len(levels) != len(parts):
            return False, None
        rid = None
        for want, got in zip(parts, levels, strict=True):
            if want == ID_SLOT:
                rid = robot_number(got)
                if rid is None:
                    return False, None
            elif want != got:
                return False, None
        return True, rid


BELIEF_KEY = KeyPattern("belief", "belief/<id>")
MEAS_KEY = KeyPattern("meas", "meas/<id>")
STATE_KEY = KeyPattern("state", "state/<id>")
CMD_KEY = KeyPattern("cmd", "robot/<id>/cmd")
SENSE_KEY = KeyPattern("sense", "world/sense/<id>")
ALIVE_KEY = KeyPattern("alive", "alive/<id>")  # a liveliness token: no message travels on it
REPORT_KEY = KeyPattern("report", "report/<id>")
CLOCK_KEY = KeyPattern("clock", "world/clock")
RESULT_KEY = KeyPattern("result", "world/result")
LINKLOSS_KEY = KeyPattern("linkloss", "ctl/linkloss")
RECOVER_KEY = KeyPattern("recover", "recover/<id>")  # robot <id>'s queryable: its recent shares again
RELAY_KEY = KeyPattern("relay", "relay/<id>")  # robot <id> passes on a peer's share (a radio of limited range)
# the driver layer (docs/protocol.md §8): robot <id>'s body, owned by its driver process
DRIVE_KEY = KeyPattern("drive", "driver/<id>/drive")  # robot -> driver: the velocity command
ODOM_KEY = KeyPattern("odom", "driver/<id>/odom")  # driver -> robot: the pose estimate
GAS_KEY = KeyPattern("gas", "driver/<id>/gas")  # driver -> robot: measured gas readings
WIND_KEY = KeyPattern("wind", "driver/<id>/wind")  # driver -> robot: anemometer readings
TRUTH_KEY = KeyPattern("truth", "driver/<id>/truth")  # simulated driver -> world: the body's true pose
GAS_AT_KEY = KeyPattern("gas_at", "world/gas/<id>")  # the world's queryable: the gas where a body is
KEY_PATTERNS = (
    BELIEF_KEY,
    MEAS_KEY,
    STATE_KEY,
    CMD_KEY,
    SENSE_KEY,
    ALIVE_KEY,
    REPORT_KEY,
    CLOCK_KEY,
    RESULT_KEY,
    LINKLOSS_KEY,
    RECOVER_KEY,
    RELAY_KEY,
    DRIVE_KEY,
    ODOM_KEY,
    GAS_KEY,
    WIND_KEY,
    TRUTH_KEY,
    GAS_AT_KEY,
)
"""Every key of the protocol (docs/protocol.md §1)."""


@dataclass(frozen=True)
class Keys:
    """The key expressions of docs/protocol.md, under an optional run prefix (``<prefix>/gsl/...``) so
    that several runs can share one network."""

    prefix: str = ""

    def __post_init__(self):
        if any(c in self.prefix for c in "*$?#") or self.prefix.startswith("/") or self.prefix.endswith("/"):
            raise ConfigError(
                "--prefix",
                "prefix",
                f"run prefix {self.prefix!r} must be a plain key path (no wildcards, no leading or trailing '/')",
            )

    def _k(self, *parts: object) -> str:
        head = [self.prefix] if self.prefix else []
        return "/".join([*head, "gsl", *map(str, parts)])

    def key(self, pattern: KeyPattern, rid: int | str | None = None) -> str:
        """The key of ``pattern`` (naming robot ``rid``, or ``*``, for a per-robot one)."""
        return self._k(*pattern.levels(rid))

    # one key per robot
    def belief(self, rid: int | str) -> str:
        return self.key(BELIEF_KEY, rid)

    def meas(self, rid: int | str) -> str:
        return self.key(MEAS_KEY, rid)

    def state(self, rid: int | str) -> str:
        return self.key(STATE_KEY, rid)

    def cmd(self, rid: int | str) -> str:
        return self.key(CMD_KEY, rid)

    def sense(self, rid: int | str) -> str:
        return self.key(SENSE_KEY, rid)

    def alive(self, rid: int | str) -> str:
        return self.key(ALIVE_KEY, rid)

    def report(self, rid: int | str) -> str:
        return self.key(REPORT_KEY, rid)

    def recover(self, rid: int | str) -> str:
        return self.key(RECOVER_KEY, rid)

    def relay(self, rid: int | str) -> str:
        return self.key(RELAY_KEY, rid)

    # the driver layer: robot rid's body
    def drive(self, rid: int | str) -> str:
        return self.key(DRIVE_KEY, rid)

    def odom(self, rid: int | str) -> str:
        return self.key(ODOM_KEY, rid)

    def gas(self, rid: int | str) -> str:
        return self.key(GAS_KEY, rid)

    def wind(self, rid: int | str) -> str:
        return self.key(WIND_KEY, rid)

    def truth(self, rid: int | str) -> str:
        return self.key(TRUTH_KEY, rid)

    def gas_at(self, rid: int | str) -> str:
        return self.key(GAS_AT_KEY, rid)

    # shared keys
    @property
    def clock(self) -> str:
        return self.key(CLOCK_KEY)

    @property
    def world_result(self) -> str:
        return self.key(RESULT_KEY)

    @property
    def linkloss(self) -> str:
        return self.key(LINKLOSS_KEY)

    @property
    def everything(self) -> str:
        return self._k("**")

    # parsing
    def parse(self, key: str, patterns: tuple[KeyPattern, ...] = KEY_PATTERNS) -> tuple[str, int | None] | None:
        """(kind, robot id or None for a shared key) of a key of this run, or None for a key
        outside the protocol (another run's, a non-canonical robot id, no such pattern)."""
        parts = str(key).split("/")
        if self.prefix:
            head = self.prefix.split("/")
            if parts[: len(head)] != head:
                return None
            parts = parts[len(head) :]
        if not parts or parts[0] != "gsl":
            return None
        for pattern in patterns:
            matched, rid = pattern.match(parts[1:])
            if matched:
                return pattern.kind, rid
        return None

    def robot_id(self, key: str) -> int | None:
        """The robot id a per-robot key names (``gsl/belief/3`` → 3), or None."""
        parsed = self.parse(key)
        return None if parsed is None else parsed[1]

    def kind(self, key: str) -> str | None:
        """Which message type a key carries: 'belief', 'meas', 'state', 'cmd', 'sense',
        'report', 'clock', 'result', 'linkloss', 'recover', the driver layer's 'drive', 'odom', 'gas',
        'wind', 'truth', 'gas_at' ('alive' for a liveliness token), or None for a key outside the
        protocol."""
        parsed = self.parse(key)
        return None if parsed is None else parsed[0]
