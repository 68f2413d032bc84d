"""Link loss applied on each robot's receive path (pure, seeded).

Zenoh runs over TCP, so real packet loss becomes delay, and its interceptors cannot drop at
random (docs/traffic.md). Loss is therefore injected where it can be
controlled and repeated: every receiver decides, for each message it would deliver, whether the
link from the sender dropped it. The batch runtime and the swarm use this same model with the same
per-receiver generators and draw in the same order (messages by sender, then sequence number), so
a lossy lockstep mission is identical in both runtimes.

A specification (``LinkLossSpec``, the wire message of ``gsl/ctl/linkloss``) has:
- ``default``: loss probability of every directed link;
- ``links``: per-link probabilities, ``"i->j"``, ``"*->j"`` (everything j receives) or ``"i->*"``;
  the most specific entry wins (``i->j``, then ``*->j``, then ``i->*``, then the default);
- ``partitions``: robots cut off from everybody else during [start_s, end_s) of simulated time
  (nothing crosses the cut, in either direction);
- ``burst``: a two-state Gilbert–Elliott channel per directed link: before each message the link
  moves good→bad with probability ``p_enter`` and bad→good with ``p_leave``; it then loses the
  message with probability ``loss_bad`` in the bad state and with the link's probability in the
  good state.
"""

from __future__ import annotations

import numpy as np

from swarm.wire import LinkBurst, LinkLossSpec, Partition

__all__ = [
    "LinkBurst",
    "LinkLossSpec",
    "Partition",
    "ReceiverLinks",
    "link_robot_ids",
    "parse_partitions",
    "parse_burst",
    "parse_links",
    "receiver_rng",
]


def receiver_rng(seed: int, receiver: int) -> np.random.Generator:
    """Robot ``receiver``'s link generator for trial ``seed``: child (2, receiver) of the trial's
    SeedSequence, the link stream of the seed layout (trial, gas, link, robots...; docs/architecture.md)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(2, int(receiver))))


class ReceiverLinks:
    """The links into one receiver: ``delivers(sender, t_sim)`` draws whether a message arrives."""

    def __init__(self, spec: LinkLossSpec, receiver: int, rng: np.random.Generator):
        self.receiver = int(receiver)
        self._rng = rng
        self.dropped = 0
        self.set_spec(spec)

    def set_spec(self, spec: LinkLossSpec) -> None:
        """Take a new specification (from the link-loss tool); burst states start good again."""
        self.spec = spec
        self._bad: dict[int, bool] = {}

    def probability(self, sender: int) -> float:
        links = self.spec.links
        for key in (f"{sender}->{self.receiver}", f"*->{self.receiver}", f"{sender}->*"):
            if key in links:
                return links[key]
        return self.spec.default

    def cut(self, sender: int, t_sim: float) -> bool:
        """Whether a partition separates sender and receiver at ``t_sim``."""
        for part in self.spec.partitions:
            if part.start_s <= t_sim < part.end_s and ((sender in part.robots) != (self.receiver in part.robots)):
                return True
        return False

    def delivers(self, sender: int, t_sim: float) -> bool:
        if self.cut(sender, t_sim):
            self.dropped += 1
            return False
        p = self.probability(sender)
        burst = self.spec.burst
        if burst is not None:
            u_state, u_loss = self._rng.random(2)  # always two draws: the sequence stays aligned
            bad = self._bad.get(sender, False)
            bad = (u_state >= burst.p_leave) if bad else (u_state < burst.p_enter)
            self._bad[sender] = bad
            lost = u_loss < (burst.loss_bad if bad else p)
        else:
            lost = p > 0.0 and self._rng.random() < p
        if lost:
            self.dropped += 1
        return not lost


def parse_links(items: str | list[str]) -> dict[str, float]:
    """``"0->2=0.5,*->1=1"`` (or a list of such texts; ``,`` and ``;`` separate) →
    {"0->2": 0.5, "*->1": 1.0}; raises ValueError naming the item (a bad form, a self-link ``1->1``,
    a probability outside [0, 1]). The mission config checks the ids against its team."""
    texts = [items] if isinstance(items, str) else list(items)
    out: dict[str, float] = {}
    for item in (t.strip() for text in texts for t in text.replace(";", ",").split(",") if t.strip()):
        try:
            link, p = item.split("=")
            src, dst = link.split("->")
            if not ((src == "*" or src.isdigit()) and (dst == "*" or dst.isdigit())) or src == dst == "*":
                raise ValueError
            key, loss = f"{src}->{dst}", float(p)
        except ValueError:
            raise ValueError(f"link {item!r} must look like 0->2=0.5 (ids or *, probability)") from None
        if src == dst:
            raise ValueError(f"link {item!r} is a self-link; a robot never receives from itself")
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"link {item!r}: the loss must be a probability in [0, 1], got {loss}")
        out[key] = loss
    return out


def link_robot_ids(link: str) -> tuple[int, ...]:
    """The robot ids a link key names: ``"0->2"`` → (0, 2), ``"*->1"`` → (1,)."""
    return tuple(int(end) for end in link.split("->") if end != "*")


def parse_partitions(text: str) -> tuple[Partition, ...]:
    """``"1@60-120"`` or ``"0,1@30-90;2@100-160"`` → partitions (robots @ start-end seconds)."""
    parts = []
    for chunk in filter(None, (c.strip() for c in text.split(";"))):
        try:
            ids, window = chunk.split("@")
            start, end = window.split("-")
            parts.append(Partition(tuple(int(i) for i in ids.split(",")), float(start), float(end)))
        except ValueError:
            raise ValueError(f"partition {chunk!r} must look like 1@60-120 or 0,1@60-120") from None
    return tuple(parts)


def parse_burst(text: str) -> LinkBurst | None:
    """``"0.05,0.3"`` or ``"0.05,0.3,0.9"`` → p_enter, p_leave[, loss_bad]; empty → None."""
    if not text.strip():
        return None
    try:
        values = [float(v) for v in text.split(",")]
        if len(values) not in (2, 3):
            raise ValueError
    except ValueError:
        raise ValueError(f"burst {text!r} must look like p_enter,p_leave[,loss_bad]") from None
    return LinkBurst(*values)
