"""world.cache.load_arrays(mmap=True): the same arrays as a plain load, read-only maps of the file;
the plume table a robot loads is one (docs/benchmarks-footprint.md)."""

from __future__ import annotations

import numpy as np
import pytest

from world.cache import _digest, load_arrays, save_arrays


def _arrays():
    rng = np.random.default_rng(3)
    return {
        "table": rng.random((40, 17)).astype(np.float32),
        "fortran": np.asfortranarray(rng.random((5, 6))),
        "flags": rng.random((7, 3)) < 0.5,
        "scalar": np.array(2.5),
        "empty": np.zeros((0, 4)),
        "ints": np.arange(12, dtype=np.int64).reshape(3, 4),
    }


def test_mapped_arrays_equal_the_loaded_ones_and_are_read_only(tmp_path):
    path = tmp_path / "a.npz"
    arrays = _arrays()
    save_arrays(path, "k", arrays)
    plain = load_arrays(path, "k")
    mapped = load_arrays(path, "k", mmap=True)
    assert plain is not None and mapped is not None and set(plain) == set(mapped) == set(arrays)
    for name, a in arrays.items():
        for got in (plain[name], mapped[name]):
            assert got.dtype == a.dtype and got.shape == a.shape
            np.testing.assert_array_equal(got, a)
    assert _digest(mapped) == _digest(plain) == _digest(arrays)
    table = mapped["table"]
    assert type(table) is np.ndarray and not table.flags.writeable
    assert isinstance(table.base, np.memmap) and str(table.base.filename) == str(path.resolve())
    with pytest.raises(ValueError, match="read-only"):
        table[0, 0] = 1.0
    assert mapped["fortran"].flags.f_contiguous


def test_the_digest_is_the_one_of_the_bytes(tmp_path):
    """_digest hashes the arrays' bytes without copying them: the digests of files written before
    the change still verify (the same bytes as ``tobytes()``)."""
    import hashlib

    arrays = _arrays()
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    assert _digest(arrays) == h.hexdigest()


def test_a_stale_truncated_or_altered_file_is_none_when_mapped_too(tmp_path):
    path = tmp_path / "a.npz"
    save_arrays(path, "k", _arrays())
    assert load_arrays(path, "other", mmap=True) is None  # stale
    data = bytearray(path.read_bytes())
    cut = tmp_path / "cut.npz"
    cut.write_bytes(bytes(data[: len(data) // 2]))
    assert load_arrays(cut, "k", mmap=True) is None  # truncated
    altered = tmp_path / "altered.npz"
    i = data.index(b"NUMPY", data.index(b"table.npy")) + 200  # a byte inside the table's data
    data[i] ^= 0xFF
    altered.write_bytes(bytes(data))
    assert load_arrays(altered, "k", mmap=True) is None  # fails its digest


def test_a_robot_table_from_the_cache_is_a_read_only_map(wind_cache_dir):
    from tools.mission import MissionConfig, mission_knowledge

    config = MissionConfig(map="office")
    built = mission_knowledge(config, wind_cache_dir)  # built here or read from the session's cache
    again = mission_knowledge(config, wind_cache_dir)  # read from the cache, as every robot does
    values = again.table.values
    assert not values.flags.writeable and isinstance(values.base, np.memmap)
    assert str(values.base.filename).startswith(str(wind_cache_dir))
    np.testing.assert_array_equal(values, built.table.values)
    assert values.dtype == np.float32
