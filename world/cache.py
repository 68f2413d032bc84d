"""On-disk cache of computed arrays (wind fields, plume tables), keyed by content and verified on load."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import struct
import zipfile
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

CACHE_ENV = "GSL_SWARM_CACHE"


def json_default(v: object) -> object:
    """``json.dumps(default=...)`` for the project's files and records: numpy scalars as Python
    numbers, arrays as lists; anything else is an error."""
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"{type(v).__name__} is not JSON serialisable")


def default_cache_dir(override: str | Path | None = None) -> Path:
    """``override``, else $GSL_SWARM_CACHE, else ~/.cache/gsl-swarm."""
    if override is not None:
        return Path(override)
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    return Path.home() / ".cache" / "gsl-swarm"


def content_key(*parts: object) -> str:
    """A stable hex key for JSON-serialisable parts (dataclass dicts, version strings, numbers)."""
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.reshape(-1).view(np.uint8).data if a.dtype.itemsize else b"")  # a.tobytes(), uncopied
    return h.hexdigest()


def save_arrays(path: Path, key: str, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` with ``key`` and a digest of their bytes, atomically (temp file + rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = json.dumps({"key": key, "digest": _digest(arrays)})
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        # numpy's stub: an **arrays name could be its allow_pickle flag
        np.savez(fh, __meta__=np.frombuffer(meta.encode(), dtype=np.uint8), **arrays)  # type: ignore[arg-type]
    os.replace(tmp, path)


def _mapped(path: Path, zf: zipfile.ZipFile, member: str) -> np.ndarray | None:
    """The array of ``member`` (an ``.npy`` stored uncompressed, as np.savez writes it) mapped
    read-only from the file, or None where it cannot be (compressed, object dtype)."""
    info = zf.getinfo(member)
    if info.compress_type != zipfile.ZIP_STORED:
        return None
    with open(path, "rb") as fh:
        fh.seek(info.header_offset)
        local = fh.read(30)  # the member's local header: its name and extra field lengths at 26, 28
        if len(local) != 30 or local[:4] != b"PK\x03\x04":
            raise ValueError(f"bad local header of {member}")
        n_name, n_extra = struct.unpack("<HH", local[26:30])
        fh.seek(info.header_offset + 30 + n_name + n_extra)
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        offset = fh.tell()
    if dtype.hasobject:
        return None
    if offset + dtype.itemsize * int(np.prod(shape)) > path.stat().st_size:
        raise ValueError(f"{member} is truncated")
    if not shape or 0 in shape:
        return None  # nothing worth mapping (and mmap cannot map zero bytes)
    mapped = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order="F" if fortran else "C")
    return np.asarray(mapped)  # a plain read-only ndarray over the mapping (keeps it alive)


def load_arrays(path: Path, key: str, *, mmap: bool = False) -> dict[str, np.ndarray] | None:
    """The arrays stored at ``path`` if the file is intact and was made for ``key``, else None.

    A missing file returns None quietly; a stale, truncated or altered file is logged and
    returns None so the caller rebuilds it. ``mmap``: the arrays are read-only memory maps of
    the file (numpy's .npz members are stored uncompressed), so that processes on one host that
    load the same file share its pages in the page cache instead of holding a copy each; for
    arrays nobody writes into (a write raises). The file is never changed in place
    (``save_arrays`` replaces it), so a mapping stays valid.
    """
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(bytes(data["__meta__"]).decode())
            arrays = {}
            for name in data.files:
                if name == "__meta__":
                    continue
                mapped = _mapped(path, data.zip, f"{name}.npy") if mmap else None
                arrays[name] = data[name] if mapped is None else mapped
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError, json.JSONDecodeError) as exc:
        log.warning("cache file %s is unreadable (%s); rebuilding", path, exc)
        return None
    if meta.get("key") != key:
        log.warning("cache file %s was made for other inputs (stale); rebuilding", path)
        return None
    if meta.get("digest") != _digest(arrays):
        log.warning("cache file %s fails its digest check (corrupted); rebuilding", path)
        return None
    return arrays
