"""The paper's data-driven plume model (DDPM): a U-Net that maps the environment and a candidate
source to the steady plume, trained on the exact solver's output (docs/plume-model.md, DDPM).

Inputs, in the seed authors' manner (docs/plume-model.md), on the plume grid padded to
a multiple of 16 cells with solid cells (:class:`LayoutEncoding`):

0. flow-region labels / 4: 0 solid, 1 fluid, 2 fluid cell on a wall, 3 on an inlet, 4 on an outlet;
1. signed distance to the nearest solid cell or wall (m; negative inside solids);
2. the inlet speed (m/s) on inlet cells, 0 elsewhere (the seed's model had one fixed inlet; ours
   is trained on layouts with different inlet speeds, which it cannot tell apart otherwise);
3., 4. only with ``DDPMConfig.wind_channels``: the steady wind's x and y components (m/s) on the
   plume grid, 0 in solids (ours, not the seed's: the network then learns the dispersion on a given
   flow instead of also guessing the flow from the geometry);
last. the source: inverse distance with a floor, 0.5·h / max(d, 0.5·h) ∈ (0, 1] (h the plume cell).

Output: t = log10(c / c_max), the log of the concentration relative to the field's own maximum,
floored at log10(PlumeParams.relative_floor) = −6 like the exact table. The estimator ranks each
candidate's predictions on their own, so a per-candidate scale carries no information; tables of
this model have a maximum of 1 per column (not ppm per unit release).

Torch is imported lazily (only when a network is built, trained or run).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from scipy import ndimage

from knowledge.plume import PlumeParams
from swarm.errors import ConfigError, DDPMCheckpointError  # the tools import DDPMCheckpointError from here
from world.flow import WindField
from world.geometry import INLET, OUTLET, WALL, rasterize
from world.maps import MapSpec

DDPM_VERSION = "ddpm-unetex-1"
CHECKPOINT_FORMAT = 1
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "data" / "ddpm-builtin.pt"
SOLID, FLUID, WALL_CELL, INLET_CELL, OUTLET_CELL = 0, 1, 2, 3, 4
N_STATIC = 3


@dataclass(frozen=True)
class DDPMConfig:
    """The network and its encoding (stored in every checkpoint).

    filters, kernel_size, layers: UNetEx (DeepCFD); the seed's DDPM used (8, 16, 32, 32), 5, 3.
    cell_size_m: the plume grid the model predicts on (PlumeParams' 0.1 m).
    pad_multiple: inputs are padded with solid cells to a multiple of this (2**len(filters)).
    log_floor: log10 of the relative floor of the targets (PlumeParams.relative_floor = 1e-6).
    zero_below_log10: table entries below this log10 of the column's maximum become exactly 0.
        The exact table's floor is −6; the network's predictions in the floored region scatter
        around −6, so its cut sits above it to give the same exact zeros (ties) there.
    source_floor_cells: the source channel is inverse distance floored at this many cells.
    wind_channels: also feed the wind (u, v in m/s on the plume grid) as two input channels; the
        table then needs the map's wind. False is the seed authors' inputs.
    source_skip: the network adds a learned multiple of max(log10 s, −1) of its source channel s to
        its output (knowledge/ddpm_net.py): keeps the plume's peak at the source. False: plain UNetEx.
    """

    filters: tuple[int, ...] = (8, 16, 32, 32)
    kernel_size: int = 5
    layers: int = 3
    cell_size_m: float = PlumeParams().cell_size_m
    pad_multiple: int = 16
    log_floor: float = math.log10(PlumeParams().relative_floor)
    zero_below_log10: float = -5.0
    source_floor_cells: float = 0.5
    wind_channels: bool = False
    source_skip: bool = False

    @property
    def n_static(self) -> int:
        return N_STATIC + (2 if self.wind_channels else 0)

    @property
    def in_channels(self) -> int:
        return self.n_static + 1

    @classmethod
    def from_dict(cls, data: dict) -> DDPMConfig:
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown)}")
        data = dict(data)
        if "filters" in data:
            data["filters"] = tuple(int(v) for v in data["filters"])
        return cls(**data)


@dataclass(frozen=True, eq=False)
class LayoutEncoding:
    """The static input channels of one map on the padded plume grid.

    static: (3, H, W) float32 — labels / 4, signed distance (m), inlet speed (m/s); (5, H, W) with
        the wind's u, v (m/s) appended when the config has wind_channels.
    solid: (ny, nx) bool on the unpadded plume grid (True: solid, its table rows are 0).
    labels: (ny, nx) int8 flow-region labels on the unpadded grid.
    offset: (rows, cols) of padding before the grid; cell_size_m: h.
    """

    static: np.ndarray
    solid: np.ndarray
    labels: np.ndarray
    offset: tuple[int, int]
    cell_size_m: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.solid.shape

    @property
    def padded_shape(self) -> tuple[int, int]:
        return self.static.shape[1:]

    def crop(self, padded: np.ndarray) -> np.ndarray:
        """(..., H, W) -> (..., ny, nx)."""
        j0, i0 = self.offset
        ny, nx = self.shape
        return padded[..., j0 : j0 + ny, i0 : i0 + nx]

    def grid_xy_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre x (W,) and y (H,) of the padded grid in the map frame (m)."""
        j0, i0 = self.offset
        h_, w_ = self.padded_shape
        h = self.cell_size_m
        return (np.arange(w_) - i0 + 0.5) * h, (np.arange(h_) - j0 + 0.5) * h


def _coarse_kinds(kind: np.ndarray, factor: int) -> np.ndarray:
    """Boundary face kinds on a coarser grid: an opening wins over a wall (any fine face)."""
    k = kind.reshape(-1, factor)
    out = np.full(k.shape[0], WALL, dtype=np.int8)
    out[(k == OUTLET).any(axis=1)] = OUTLET
    out[(k == INLET).any(axis=1)] = INLET
    return out


def encode_layout(spec: MapSpec, config: DDPMConfig = DDPMConfig(), wind: WindField | None = None) -> LayoutEncoding:
    """The static channels of ``spec`` (deterministic, from the map file alone; with
    ``config.wind_channels`` also from ``wind``, the map's steady wind, which is then required)."""
    h = config.cell_size_m
    fine = rasterize(spec)
    factor = round(h / fine.cell_size_m)
    if factor < 1 or abs(h / fine.cell_size_m - factor) > 1e-6:
        raise ValueError(f"plume cell {h} m is not a whole multiple of the map cell {fine.cell_size_m} m")
    ny, nx = fine.ny // factor, fine.nx // factor
    # a plume cell is solid only if all its fine cells are (WindField.coarsen's rule)
    solid = cast(np.ndarray, fine.solid.reshape(ny, factor, nx, factor).all(axis=(1, 3)))  # (ny, nx), not a scalar
    labels = np.where(solid, SOLID, FLUID).astype(np.int8)
    speed = np.zeros((ny, nx))
    inflow = {
        w: getattr(fine, f"{w}_inflow_mps").reshape(-1, factor).max(axis=1) for w in ("west", "east", "south", "north")
    }
    edges: dict[str, tuple[slice | int, slice | int]] = {
        "west": (slice(None), 0),
        "east": (slice(None), nx - 1),
        "south": (0, slice(None)),
        "north": (ny - 1, slice(None)),
    }
    for wall, idx in edges.items():
        kinds = _coarse_kinds(getattr(fine, f"{wall}_kind"), factor)
        edge = labels[idx]
        fluid = edge != SOLID
        code = np.select([kinds == INLET, kinds == OUTLET], [INLET_CELL, OUTLET_CELL], WALL_CELL)
        # an opening label is never overwritten by the neighbouring wall's (corner cells)
        edge[fluid] = np.maximum(edge[fluid], code[fluid])
        labels[idx] = edge
        sp = speed[idx]
        sp[fluid & (kinds == INLET)] = inflow[wall][fluid & (kinds == INLET)]
        speed[idx] = sp
    m = config.pad_multiple
    hh, ww = math.ceil(ny / m) * m, math.ceil(nx / m) * m
    if hh == ny:
        hh += m  # keep at least one ring of solid padding: the walls of the distance field
    if ww == nx:
        ww += m
    j0, i0 = (hh - ny) // 2, (ww - nx) // 2
    pad_solid = np.ones((hh, ww), dtype=bool)
    pad_solid[j0 : j0 + ny, i0 : i0 + nx] = solid
    outside = ndimage.distance_transform_edt(~pad_solid) * h
    inside = ndimage.distance_transform_edt(pad_solid) * h
    sdf = np.where(pad_solid, -inside, outside)
    pad_labels = np.zeros((hh, ww))
    pad_labels[j0 : j0 + ny, i0 : i0 + nx] = labels
    pad_speed = np.zeros((hh, ww))
    pad_speed[j0 : j0 + ny, i0 : i0 + nx] = speed
    channels = [pad_labels / 4.0, sdf, pad_speed]
    if config.wind_channels:
        channels += _wind_channels(spec, wind, config, (ny, nx), (hh, ww), (j0, i0))
    static = np.stack(channels).astype(np.float32)
    return LayoutEncoding(static=static, solid=solid, labels=labels, offset=(j0, i0), cell_size_m=h)


def _wind_channels(spec: MapSpec, wind: WindField | None, config: DDPMConfig, shape, padded_shape, offset) -> list:
    if wind is None:
        raise ValueError(f"map {spec.name!r}: this DDPM takes the wind as input (wind_channels) but none was given")
    factor = round(config.cell_size_m / wind.cell_size_m)
    if factor < 1 or abs(config.cell_size_m / wind.cell_size_m - factor) > 1e-6:
        raise ValueError(
            f"map {spec.name!r}: plume cell {config.cell_size_m} m is not a whole multiple of the "
            f"wind cell {wind.cell_size_m} m"
        )
    coarse = wind.coarsen(factor) if factor > 1 else wind
    if coarse.shape != tuple(shape):
        raise ValueError(f"map {spec.name!r}: wind grid {coarse.shape} does not match the plume grid {tuple(shape)}")
    vel = coarse.cell_velocity_mps()
    out = []
    for comp in range(2):
        pad = np.zeros(padded_shape)
        pad[offset[0] : offset[0] + shape[0], offset[1] : offset[1] + shape[1]] = vel[..., comp]
        out.append(pad)
    return out


def source_channel(encoding: LayoutEncoding, sources_xy: np.ndarray, config: DDPMConfig = DDPMConfig()) -> np.ndarray:
    """(N, 2) m -> (N, H, W) float32: 0.5·h / max(d, 0.5·h), d the distance to the source."""
    xs, ys = encoding.grid_xy_m()
    src = np.asarray(sources_xy, dtype=float).reshape(-1, 2)
    d = np.hypot(xs[None, None, :] - src[:, 0, None, None], ys[None, :, None] - src[:, 1, None, None])
    r0 = config.source_floor_cells * config.cell_size_m
    return (r0 / np.maximum(d, r0)).astype(np.float32)


def log_target(fields: np.ndarray, config: DDPMConfig = DDPMConfig()) -> np.ndarray:
    """Exact fields (N, ny, nx) ppm -> t = max(log10(c / max c), log_floor), float32."""
    f = np.asarray(fields, dtype=np.float64)
    peak = f.reshape(len(f), -1).max(axis=1)
    if np.any(peak <= 0):
        raise ValueError("a field without any positive concentration has no log target")
    rel = f / peak[:, None, None]
    with np.errstate(divide="ignore"):
        t = np.log10(rel)
    return np.maximum(t, config.log_floor).astype(np.float32)


# ---------------------------------------------------------------------------------- network


def build_network(config: DDPMConfig):
    """A fresh UNetEx for ``config`` (torch imported here)."""
    from knowledge.ddpm_net import UNetEx

    return UNetEx(
        config.in_channels, 1, config.kernel_size, tuple(config.filters), config.layers, source_skip=config.source_skip
    )


def network_input(encoding: LayoutEncoding, sources_xy: np.ndarray, config: DDPMConfig = DDPMConfig()):
    """(N, in_channels, H, W) float32 torch tensor for N sources on one layout."""
    import torch

    src = source_channel(encoding, sources_xy, config)
    static = np.broadcast_to(encoding.static, (len(src),) + encoding.static.shape)
    return torch.from_numpy(np.concatenate([static, src[:, None]], axis=1))


# ------------------------------------------------------------------------------- checkpoint


@dataclass(frozen=True)
class Checkpoint:
    """A trained DDPM: weights, config, the training data's hash and what training reported.

    members: the weights of further networks of the same config (an ensemble, :func:`ensemble`);
    the model is then the mean of the members' predictions t, each clipped to [log_floor, 0]
    first. ``training`` of an ensemble holds each member's training under "members".
    """

    config: DDPMConfig
    state: dict[str, Any]
    data_hash: str
    training: dict = field(default_factory=dict)
    version: str = DDPM_VERSION
    path: str = "<memory>"
    members: tuple = ()

    @property
    def states(self) -> tuple:
        return (self.state, *self.members)

    def network(self):
        nets = []
        for state in self.states:
            net = build_network(self.config)
            try:
                net.load_state_dict(state)
            except RuntimeError as exc:
                raise DDPMCheckpointError(
                    self.path, f"weights do not fit the stored config: {str(exc).splitlines()[0]}"
                ) from None
            net.eval()
            nets.append(net)
        if len(nets) == 1:
            return nets[0]
        from knowledge.ddpm_net import ClippedMean

        return ClippedMean(nets, self.config.log_floor, 0.0).eval()


def ensemble(checkpoints: list[Checkpoint]) -> Checkpoint:
    """One checkpoint whose model is the mean of ``checkpoints``' (clipped) predictions; they
    must share the config and the training data (a DDPMCheckpointError naming the odd one
    otherwise; both errors are GslErrors and ValueErrors)."""
    if len(checkpoints) < 2:
        raise ConfigError("<ensemble>", "checkpoints", f"an ensemble needs at least two, got {len(checkpoints)}")
    first = checkpoints[0]
    for c in checkpoints[1:]:
        if c.config != first.config:
            raise DDPMCheckpointError(c.path, f"its config differs from {first.path}'s")
        if c.data_hash != first.data_hash:
            raise DDPMCheckpointError(
                c.path, f"trained on data {c.data_hash[:16]}, {first.path} on {first.data_hash[:16]}"
            )
    states = [s for c in checkpoints for s in c.states]
    members = [c.training for c in checkpoints]
    return Checkpoint(
        config=first.config,
        state=states[0],
        data_hash=first.data_hash,
        members=tuple(states[1:]),
        training={"members": members, "sources": [c.path for c in checkpoints]},
    )


def weights_digest(states) -> str:
    """state_digest of a single network; for an ensemble, sha256 over the members' digests."""
    digests = [state_digest(s) for s in states]
    return digests[0] if len(digests) == 1 else hashlib.sha256("".join(digests).encode()).hexdigest()


def state_digest(state: dict) -> str:
    """sha256 over the tensors of a state dict (names, dtypes, shapes, bytes)."""
    hsh = hashlib.sha256()
    for name in sorted(state):
        a = state[name].detach().cpu().contiguous().numpy()
        hsh.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode())
        hsh.update(a.tobytes())
    return hsh.hexdigest()


def save_checkpoint(path: str | Path, ckpt: Checkpoint) -> Path:
    """Write ``ckpt`` (torch.save of plain tensors and a JSON header, loadable with weights_only)."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {
        "format": CHECKPOINT_FORMAT,
        "version": ckpt.version,
        "config": asdict(ckpt.config),
        "data_hash": ckpt.data_hash,
        "weights_sha256": weights_digest(ckpt.states),
        "training": ckpt.training,
    }
    plain = lambda st: {k: v.detach().cpu().clone() for k, v in st.items()}  # noqa: E731
    blob = {"header": json.dumps(header, sort_keys=True), "state": plain(ckpt.state)}
    if ckpt.members:
        blob["members"] = [plain(st) for st in ckpt.members]
    buf = io.BytesIO()
    torch.save(blob, buf)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(path)
    return path


def load_checkpoint(path: str | Path = DEFAULT_CHECKPOINT, *, expect_data_hash: str | None = None) -> Checkpoint:
    """Read and verify a checkpoint; any problem is a :class:`DDPMCheckpointError` naming ``path``.

    Checked: readable (no network, ``weights_only``), this model version, a valid config, the
    weights' digest (every member's, for an ensemble), the weights fitting the config, and (if
    given) the training data's hash.
    """
    import torch

    path = Path(path)
    if not path.exists():
        raise DDPMCheckpointError(path, "no such checkpoint (retrain with gsl-train-plume)")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        header = json.loads(blob["header"])
        state = blob["state"]
        members = tuple(blob.get("members", ()))
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a damaged file
        raise DDPMCheckpointError(
            path, f"unreadable checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        ) from None
    if header.get("format") != CHECKPOINT_FORMAT or header.get("version") != DDPM_VERSION:
        raise DDPMCheckpointError(
            path,
            f"made for model {header.get('version')!r} format {header.get('format')!r}; "
            f"this build reads {DDPM_VERSION!r} format {CHECKPOINT_FORMAT}",
        )
    try:
        config = DDPMConfig.from_dict(header["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise DDPMCheckpointError(path, f"bad model config: {exc}") from None
    if weights_digest((state, *members)) != header.get("weights_sha256"):
        raise DDPMCheckpointError(path, "weights fail their sha256 check (corrupted or edited)")
    data_hash = str(header.get("data_hash", ""))
    if expect_data_hash is not None and data_hash != expect_data_hash:
        raise DDPMCheckpointError(path, f"trained on data {data_hash[:16]}, expected {expect_data_hash[:16]}")
    ckpt = Checkpoint(
        config=config,
        state=state,
        data_hash=data_hash,
        training=header.get("training", {}),
        version=header["version"],
        path=str(path),
        members=members,
    )
    ckpt.network()  # the weights must fit the config
    return ckpt


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# -------------------------------------------------------------------------------- inference


def predict_log(
    net, encoding: LayoutEncoding, sources_xy: np.ndarray, config: DDPMConfig, batch: int = 64
) -> np.ndarray:
    """The network's t = log10(c / c_max) for each source, (N, ny, nx) float32, clipped to
    [log_floor, 0]; solid cells carry log_floor."""
    import torch

    src = np.asarray(sources_xy, dtype=float).reshape(-1, 2)
    out = np.empty((len(src),) + encoding.shape, dtype=np.float32)
    with torch.no_grad():
        for s in range(0, len(src), batch):
            y = net(network_input(encoding, src[s : s + batch], config))[:, 0].numpy()
            out[s : s + batch] = encoding.crop(y)
    out = np.clip(out, config.log_floor, 0.0)
    out[:, encoding.solid] = config.log_floor
    return out


def table_from_log(t: np.ndarray, encoding: LayoutEncoding, config: DDPMConfig) -> np.ndarray:
    """(N, ny, nx) log10 predictions -> the (ny·nx, N) float32 prediction table: 10^(t − max t)
    per column, exact 0 below ``zero_below_log10`` and in solid cells."""
    n = len(t)
    flat = t.reshape(n, -1).astype(np.float64)
    rel = flat - flat.max(axis=1, keepdims=True)
    values = np.where(rel < config.zero_below_log10, 0.0, 10.0**rel)
    values[:, encoding.solid.ravel()] = 0.0
    return np.ascontiguousarray(values.T, dtype=np.float32)


def ddpm_table(
    ckpt: Checkpoint, spec: MapSpec, candidates_xy: np.ndarray, batch: int = 64, wind: WindField | None = None
) -> np.ndarray:
    """The DDPM's (ny·nx, N_e) prediction table of ``spec`` for the candidates (``wind``: the
    map's wind, needed by a model with wind channels, ignored by one without)."""
    encoding = encode_layout(spec, ckpt.config, wind)
    t = predict_log(ckpt.network(), encoding, candidates_xy, ckpt.config, batch)
    return table_from_log(t, encoding, ckpt.config)
