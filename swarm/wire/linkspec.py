"""The link-loss specification (what every receiver drops; swarm.linkloss explains the model),
carried by a ``linkloss`` message."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Partition:
    """Robots cut off from the rest of the team during [start_s, end_s) of simulated time."""

    robots: tuple[int, ...]
    start_s: float
    end_s: float

    def __post_init__(self):
        if not self.robots or any(r < 0 for r in self.robots):
            raise ValueError(f"partition needs robot ids >= 0, got {self.robots}")
        if not (math.isfinite(self.start_s) and math.isfinite(self.end_s) and 0 <= self.start_s < self.end_s):
            raise ValueError(f"partition window must satisfy 0 <= start < end, got [{self.start_s}, {self.end_s})")


@dataclass(frozen=True)
class LinkBurst:
    """Gilbert–Elliott bursts: good→bad with p_enter, bad→good with p_leave per message; the bad
    state loses with loss_bad."""

    p_enter: float
    p_leave: float
    loss_bad: float = 1.0

    def __post_init__(self):
        for name in ("p_enter", "p_leave", "loss_bad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"burst {name} must be in [0, 1], got {v!r}")


@dataclass(frozen=True)
class LinkLossSpec:
    """What every receiver drops (swarm.linkloss explains the model)."""

    default: float = 0.0
    links: dict[str, float] = field(default_factory=dict)
    partitions: tuple[Partition, ...] = ()
    burst: LinkBurst | None = None
    # a radio of limited range (swarm.radio): a receiver hears a sender only within ``range_m`` (None:
    # everywhere), shortened by ``wall_factor`` for every wall between them (1: walls do not matter)
    range_m: float | None = None
    wall_factor: float = 1.0

    def __post_init__(self):
        if not (isinstance(self.default, (int, float)) and 0.0 <= self.default <= 1.0):
            raise ValueError(f"default loss must be in [0, 1], got {self.default!r}")
        for k, v in self.links.items():
            src, _, dst = k.partition("->")
            if not ((src == "*" or src.isdigit()) and (dst == "*" or dst.isdigit())) or src == dst:
                raise ValueError(f"link {k!r} must be i->j (i != j), *->j or i->*")
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"link {k} loss must be in [0, 1], got {v!r}")
        if self.range_m is not None and not (
            isinstance(self.range_m, (int, float)) and math.isfinite(self.range_m) and self.range_m > 0
        ):
            raise ValueError(f"radio range must be a positive number of metres, got {self.range_m!r}")
        if not (isinstance(self.wall_factor, (int, float)) and 0.0 <= self.wall_factor <= 1.0):
            raise ValueError(f"radio wall factor must be in [0, 1], got {self.wall_factor!r}")

    @property
    def lossless(self) -> bool:
        return (
            self.default == 0
            and not any(self.links.values())
            and not self.partitions
            and self.burst is None
            and self.range_m is None
        )
