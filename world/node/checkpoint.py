"""World checkpoints (lockstep, ``checkpoint=FILE``): the file format, its reader, and the
background thread that writes it.

At the start of every tick, before its readings are taken and its clock goes out, the world's
state machine copies everything it needs to go on from there (``World.snapshot()``, the tick, the
``expect`` map of its clock, the live set, the trajectory, counters: ``pack_checkpoint``) and a
:class:`CheckpointWriter` thread writes it to FILE atomically (a temporary file, then
``os.replace``). A write finishes before the next one starts (``flush``), so the file is at most
one tick behind the last clock published: a world started with ``resume=read_checkpoint(FILE, …)``
re-publishes the clock of its tick, robots that had already handled it (or the tick after)
re-send their command (docs/protocol.md §5), and the mission goes on bit for bit.

No Zenoh here: the writer is local file I/O in a thread of its own.
"""

from __future__ import annotations

import io
import json
import logging
import os
import queue
import threading
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from swarm.errors import CheckpointError
from world.cache import json_default
from world.simulation import World

CHECKPOINT_VERSION = 1

__all__ = [
    "CHECKPOINT_VERSION",
    "CheckpointError",
    "CheckpointWriter",
    "checkpoint_mission",
    "pack_checkpoint",
    "read_checkpoint",
]


def checkpoint_mission(
    map_name: str, map_hash: str, seed: int, robots: int, control_period_s: float, max_steps: int
) -> dict:
    """What a checkpoint must match to be resumed by a world."""
    return {
        "map": map_name,
        "map_hash": map_hash,
        "seed": seed,
        "robots": robots,
        "control_period_s": control_period_s,
        "max_steps": max_steps,
    }


def pack_checkpoint(meta: dict, snapshot: dict, trajectory: list) -> dict[str, np.ndarray]:
    """The arrays of one checkpoint file: the node state ``meta`` (JSON, with the world's
    ``snapshot()`` scalars under ``"world"``), the world's arrays and the trajectory so far."""
    meta = {**meta, "world": snapshot["meta"]}
    arrays = {f"world/{k}": v for k, v in snapshot["arrays"].items()}
    arrays["trajectory"] = np.array(trajectory)
    arrays["meta"] = np.frombuffer(json.dumps(meta, default=json_default).encode(), dtype=np.uint8)
    return arrays


class CheckpointWriter:
    """Writes checkpoints to ``path`` in a background thread, one at a time, each atomically
    (``path.tmp`` then ``os.replace``). ``submit`` hands one over (the thread starts with the
    first); ``flush`` waits for the one being written. A failed write is logged once and the
    mission goes on."""

    def __init__(self, path: str | Path, log: logging.Logger):
        self.path = Path(path)
        self.log = log
        self.copy_s: list[float] = []  # main-thread copy of each checkpoint (measured by the caller)
        self.wait_s: list[float] = []  # main thread waiting for the previous write
        self.write_s: list[float] = []  # background write of each checkpoint
        self._thread: threading.Thread | None = None
        self._to_write: queue.Queue = queue.Queue()
        self._error: OSError | None = None
        self._failed = False

    def flush(self) -> float:
        """Wait for the checkpoint being written (if any), report a failed write once; returns
        the seconds waited."""
        t = time.perf_counter()
        if self._thread is not None:
            self._to_write.join()
        if self._error is not None:
            if not self._failed:
                self.log.error(
                    "cannot write checkpoint %s: %s; the mission goes on (a restart would resume from an older one)",
                    self.path,
                    self._error,
                )
            self._failed, self._error = True, None
        return time.perf_counter() - t

    def submit(self, arrays: dict[str, np.ndarray], waited_s: float, copy_s: float) -> None:
        """Hand ``arrays`` (``pack_checkpoint``) to the writer thread; the caller flushed first
        (``waited_s``) and spent ``copy_s`` copying the state."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._write_loop, name="checkpoint", daemon=True)
            self._thread.start()
        self._to_write.put(arrays)  # the writer picks it up once the main thread waits for events
        self.wait_s.append(waited_s)
        self.copy_s.append(copy_s)

    def close(self) -> None:
        """Finish the queued write and stop the thread."""
        if self._thread is not None:
            self._to_write.put(None)
            self._thread.join()
            self._thread = None

    def log_summary(self) -> None:
        if not self.write_s:
            return
        ms, wms, waits = (np.array(v) * 1e3 for v in (self.copy_s, self.write_s, self.wait_s))
        self.log.info(
            "checkpoint %s written %d times: copy in the main thread median %.3f ms (max %.2f), "
            "waiting for the previous write median %.3f ms (max %.2f), background write median "
            "%.2f ms (max %.2f), %d bytes",
            self.path,
            ms.size,
            np.median(ms),
            ms.max(),
            np.median(waits),
            waits.max(),
            np.median(wms),
            wms.max(),
            self.path.stat().st_size,
        )

    def _write_loop(self) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        while (arrays := self._to_write.get()) is not None:
            t = time.perf_counter()
            try:
                with open(tmp, "wb") as f:
                    np.savez(f, **arrays)
                os.replace(tmp, self.path)
                self.write_s.append(time.perf_counter() - t)
            except OSError as exc:
                self._error = exc
            finally:
                self._to_write.task_done()
        self._to_write.task_done()


def read_checkpoint(path: str | Path, mission: dict, world: World) -> dict:
    """Read the checkpoint ``path`` of ``mission``, restore ``world`` (built for the same
    mission) from it and return the node state to hand to ``WorldNode(resume=…)``. Raises
    CheckpointError (naming the file and what is wrong) and leaves ``world`` untouched if the
    file is missing, corrupt, or of another mission (map, seed, team size, period, steps)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(path, "no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode())
        trajectory = arrays.pop("trajectory")
    except (
        OSError,
        ValueError,
        KeyError,
        EOFError,
        zipfile.BadZipFile,
        UnicodeDecodeError,
        io.UnsupportedOperation,
    ) as exc:
        raise CheckpointError(path, f"not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            path,
            f"version {meta.get('version') if isinstance(meta, dict) else None!r}, "
            f"this world reads version {CHECKPOINT_VERSION}",
        )
    theirs = meta.get("mission", {})
    for key, value in mission.items():
        if theirs.get(key) != value:
            raise CheckpointError(
                path, f"{key}: the checkpoint is of {key} {theirs.get(key)!r}, this mission has {value!r}"
            )
    try:
        snapshot = {
            "meta": meta["world"],
            "arrays": {k[len("world/") :]: v for k, v in arrays.items() if k.startswith("world/")},
        }
        state: dict[str, Any]
        state = {
            "path": str(path),
            "tick": int(meta["tick"]),
            "over": bool(meta["over"]),
            "expect": {int(r): tuple(int(s) for s in v) for r, v in meta["expect"].items()},
            "live": [int(r) for r in meta["live"]],
            "left_behind": [int(r) for r in meta["left_behind"]],
            "seq": int(meta["seq"]),
            "malformed": int(meta["malformed"]),
            "queries": int(meta["queries"]),
            "loop_wall_s": float(meta["loop_wall_s"]),
            "trajectory": [np.array(p, dtype=float) for p in trajectory],
        }
        if trajectory.ndim != 3 or trajectory.shape[1:] != (world.n_robots, 3) or len(trajectory) != state["tick"] + 1:
            raise ValueError(f"trajectory of shape {trajectory.shape} for tick {state['tick']}")
        world.restore(snapshot)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CheckpointError(path, f"incomplete or inconsistent ({type(exc).__name__}: {exc})") from None
    return state
