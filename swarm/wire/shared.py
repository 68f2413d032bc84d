"""A ``Wire`` whose receivers share decodes (``SharedDecodes``): several robots in one process —
the batch runtime's bus (tools/bus.py), a ``RobotHost`` (swarm/node/adapter.py) — hand the same
bytes object to each of them, and it is decoded once."""

from __future__ import annotations

from collections import OrderedDict

from swarm.wire.wire import Wire


class SharedDecodes:
    """A ``Wire`` whose receivers share decodes: the same bytes object on the same key, decoded
    again, gives the message decoded the first time (the payload a bus delivers to M − 1 robots is
    one object). Everything else is the wrapped wire's."""

    MEMO = 512  # payloads remembered: more than a tick's messages of a large team

    def __init__(self, wire: Wire):
        self._wire = wire
        self.keys = wire.keys
        self.encode = wire.encode
        self.key_for = wire.key_for
        self.last_stamp_ns = 0
        self._memo: OrderedDict[int, tuple[bytes, str, object, int]] = OrderedDict()

    def __getattr__(self, name: str):
        return getattr(self._wire, name)

    def decode(self, key: str, payload: bytes):
        hit = self._memo.get(id(payload))
        if hit is not None and hit[0] is payload and hit[1] == key:
            self.last_stamp_ns = hit[3]
            return hit[2]
        msg = self._wire.decode(key, payload)  # ProtocolError: not remembered, raised to each
        self.last_stamp_ns = self._wire.last_stamp_ns
        self._memo[id(payload)] = (payload, key, msg, self.last_stamp_ns)
        if len(self._memo) > self.MEMO:
            self._memo.popitem(last=False)
        return msg
