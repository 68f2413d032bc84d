"""world-render: writes the four figures, and bad input exits 2 with a message naming it."""

from __future__ import annotations

import pytest

from tools.render import main


@pytest.mark.slow
def test_renders_every_figure(tmp_path, wind_cache_dir, builtin_winds, capsys):
    out = tmp_path / "fig"
    rc = main(["--map", "office", "--out", str(out), "--average-s", "3", "--cache-dir", str(wind_cache_dir)])
    assert rc == 0
    names = {"office_wind.png", "office_filaments.png", "office_mean_concentration.png", "office_plume_model.png"}
    assert {p.name for p in out.iterdir()} == names
    for p in out.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    printed = capsys.readouterr().out.split()
    assert sorted(printed) == sorted(str(out / n) for n in names)


def test_unknown_map_exits_2(tmp_path, capsys):
    assert main(["--map", "atlantis", "--out", str(tmp_path)]) == 2
    assert "no built-in map 'atlantis'" in capsys.readouterr().err


@pytest.mark.parametrize("source, words", [("1,2,3", "expected 'x,y'"), ("4.0,3.0", "not in free space")])
def test_bad_source_exits_2(tmp_path, wind_cache_dir, capsys, source, words):
    assert main(["--map", "wind_tunnel", "--source", source, "--out", str(tmp_path)]) == 2
    assert words in capsys.readouterr().err
