"""Writes slam_office.pgm and slam_office.yaml, the worked SLAM map (docs/maps.md, "SLAM maps as
saved"): an 8 m x 4.5 m office as slam_toolbox / gmapping's map_saver would save it, not as a
drawing — the walls drawn inside a 10 m x 6.5 m image with unknown (205) all round them and a
ragged outer edge, speckles of occupied pixels in the free floor (glass, people, noise), free
pixels and laser rays in the unknown, a table, a cabinet row and a column, and the
``free_thresh: 0.25`` Nav2's map_saver writes when none is given. The vent and the return are not
in the image (a laser does not see them): slam_office.toml gives them on the drawn walls.
Deterministic (its own seeded generator). Run from anywhere: ``python make_slam_office.py``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

RES = 0.05
W_PX, H_PX = 200, 130  # 10 m x 6.5 m
FREE, OCC, UNKNOWN = 254, 0, 205
ORIGIN = (-4.3, -2.1)  # the map frame's position of the image's lower-left corner
ROOM = (0.8, 0.9, 8.8, 5.4)  # the floor, x0, y0, x1, y1 in metres from the image's corner
WALL_M = 0.15  # the laser rays in the unknown stop this far short of the south wall's inner face


def box(x: np.ndarray, y: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return (x > x0) & (x < x1) & (y > y0) & (y < y1)


def office(rng: np.random.Generator) -> np.ndarray:
    """Grey values (H, W), row 0 at the BOTTOM, metres from the image's lower-left corner."""
    x = ((np.arange(W_PX) + 0.5) * RES)[None, :]
    y = ((np.arange(H_PX) + 0.5) * RES)[:, None]
    x0, y0, x1, y1 = ROOM
    grey = np.full((H_PX, W_PX), UNKNOWN, dtype=np.uint8)
    floor = box(x, y, x0, y0, x1, y1)
    # the walls' outer face is ragged: the laser saw each wall from inside, to a depth of 2-4 pixels
    depth = rng.integers(2, 5, size=(H_PX, W_PX))
    beyond = np.maximum(np.maximum(x0 - x, x - x1).clip(0), np.maximum(y0 - y, y - y1).clip(0))  # from the floor
    grey[~floor & (beyond < depth * RES)] = OCC
    grey[floor] = FREE
    table = box(x, y, 5.2, 2.4, 6.2, 3.2)
    cabinets = box(x, y, 2.6, 4.8, 4.0, 5.4)
    column = (x - 3.0) ** 2 + (y - 2.0) ** 2 < 0.2**2
    grey[table | cabinets | column] = OCC
    # occupied speckles on the floor: 30 of 1-2 pixels, three of them in the source region's corner
    free_px = np.argwhere(grey == FREE)
    for j, i in free_px[rng.choice(len(free_px), 27, replace=False)]:
        grey[j, i] = OCC
        if rng.random() < 0.3 and grey[j, min(i + 1, W_PX - 1)] == FREE:
            grey[j, i + 1] = OCC
    for xs, ys in ((7.6, 2.1), (8.1, 3.3), (7.2, 4.4)):
        grey[int(ys / RES), int(xs / RES)] = OCC
    # the unknown margin: stray free pixels, and rays the laser cast through the south windows
    unknown_px = np.argwhere(grey == UNKNOWN)
    for j, i in unknown_px[rng.choice(len(unknown_px), 40, replace=False)]:
        grey[j, i] = FREE
    for col in (60, 61, 120, 150):
        grey[2 : int((y0 - WALL_M - 0.1) / RES), col] = FREE
    return grey


def main() -> None:
    here = Path(__file__).parent
    img = office(np.random.default_rng(20261224))[::-1]
    header = f"P5\n# slam_office: written by make_slam_office.py\n{W_PX} {H_PX}\n255\n".encode()
    (here / "slam_office.pgm").write_bytes(header + img.tobytes())
    (here / "slam_office.yaml").write_text(
        "# Written by make_slam_office.py, as Nav2's map_saver_cli writes one (free_thresh 0.25).\n"
        "image: slam_office.pgm\n"
        "mode: trinary\n"
        f"resolution: {RES}\n"
        f"origin: [{ORIGIN[0]}, {ORIGIN[1]}, 0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.25\n"
    )


if __name__ == "__main__":
    main()
