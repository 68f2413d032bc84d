"""The steady mean wind as face velocities on a MAC grid, with interpolation and coarsening."""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numba
import numpy as np


@dataclass(frozen=True, eq=False)
class WindField:
    """Steady wind on a staggered (MAC) grid of square cells of side ``cell_size_m``.

    solid: (ny, nx) bool, True inside obstacles.
    u_face_mps: (ny, nx+1) x-velocity on vertical faces; column i is the face between cells
        i-1 and i, column 0 the west boundary, column nx the east boundary.
    v_face_mps: (ny+1, nx) y-velocity on horizontal faces; row 0 is the south boundary.
    Faces touching a solid cell carry zero velocity.
    """

    cell_size_m: float
    solid: np.ndarray
    u_face_mps: np.ndarray
    v_face_mps: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.solid.shape

    def divergence_per_s(self) -> np.ndarray:
        """Discrete divergence of every cell, (ny, nx) in 1/s."""
        h = self.cell_size_m
        return (np.diff(self.u_face_mps, axis=1) + np.diff(self.v_face_mps, axis=0)) / h

    def cell_velocity_mps(self) -> np.ndarray:
        """Velocity at cell centres, (ny, nx, 2) in m/s; zero in solid cells."""
        u = 0.5 * (self.u_face_mps[:, :-1] + self.u_face_mps[:, 1:])
        v = 0.5 * (self.v_face_mps[:-1, :] + self.v_face_mps[1:, :])
        vel = np.stack([u, v], axis=-1)
        vel[self.solid] = 0.0
        return vel

    def speed_mps(self) -> np.ndarray:
        return np.linalg.norm(self.cell_velocity_mps(), axis=-1)

    def boundary_fluxes_m2ps(self) -> tuple[float, float]:
        """(inflow, outflow) volume flux per unit depth through the outer boundary, both ≥ 0."""
        h = self.cell_size_m
        out_normal = (
            np.concatenate(
                [
                    -self.u_face_mps[:, 0],
                    self.u_face_mps[:, -1],
                    -self.v_face_mps[0, :],
                    self.v_face_mps[-1, :],
                ]
            )
            * h
        )
        return float(-out_normal[out_normal < 0].sum()), float(out_normal[out_normal > 0].sum())

    def velocity_at(self, points_m: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of the cell-centre velocity; points (N, 2) m -> (N, 2) m/s."""
        vel = self.cell_velocity_mps()
        return bilinear(vel, self.cell_size_m, points_m)

    def coarsen(self, factor: int) -> WindField:
        """The same flow on cells ``factor`` times larger, by summing face fluxes.

        Each coarse cell's divergence is the sum of its fine cells' divergences, so a
        divergence-free fine field stays exactly divergence-free. A coarse cell is solid only
        when all of its fine cells are.
        """
        if factor == 1:
            return self
        ny, nx = self.shape
        if ny % factor or nx % factor:
            raise ValueError(f"grid {ny}x{nx} is not divisible by coarsening factor {factor}")
        cy, cx = ny // factor, nx // factor
        # numpy's stubs type a reduction over some axes as a scalar or an array: it is an array here
        solid = cast(np.ndarray, self.solid.reshape(cy, factor, cx, factor).all(axis=(1, 3)))
        u = self.u_face_mps[:, ::factor].reshape(cy, factor, cx + 1).sum(axis=1) / factor
        v = self.v_face_mps[::factor, :].reshape(cy + 1, cx, factor).sum(axis=2) / factor
        return WindField(cell_size_m=self.cell_size_m * factor, solid=solid, u_face_mps=u, v_face_mps=v)


def bilinear(field: np.ndarray, cell_size_m: float, points_m: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a cell-centred field (ny, nx, ...) at points (N, 2) in m.

    Points outside the ring of cell centres take the nearest edge value (clamped). Returns
    (N, ...) float64.
    """
    field = np.asarray(field)
    ny, nx = field.shape[:2]
    trailing = field.shape[2:]
    flat = np.ascontiguousarray(field.reshape(ny, nx, -1), dtype=np.float64)
    pts = np.ascontiguousarray(np.asarray(points_m, dtype=np.float64).reshape(-1, 2))
    out = _bilinear_kernel(flat, float(cell_size_m), pts)
    return out.reshape((pts.shape[0],) + trailing)


@numba.njit(cache=True)
def _bilinear_kernel(field, h, pts):
    ny, nx, nc = field.shape
    n = pts.shape[0]
    out = np.empty((n, nc))
    for k in range(n):
        fx = min(max(pts[k, 0] / h - 0.5, 0.0), nx - 1.000001)
        fy = min(max(pts[k, 1] / h - 0.5, 0.0), ny - 1.000001)
        i0 = int(fx)
        j0 = int(fy)
        tx = fx - i0
        ty = fy - j0
        for c in range(nc):
            out[k, c] = (1 - ty) * ((1 - tx) * field[j0, i0, c] + tx * field[j0, i0 + 1, c]) + ty * (
                (1 - tx) * field[j0 + 1, i0, c] + tx * field[j0 + 1, i0 + 1, c]
            )
    return out
