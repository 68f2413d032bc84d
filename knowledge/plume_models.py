"""The plume models the estimator can believe, behind one small interface and a registry.

Every model turns a map (with its wind) and the candidate sources into the same prediction table:
(ny·nx plume cells, N_e candidates) float32 on the 0.1 m plume grid, rows row-major over the full
grid, solid rows 0, and exact zeros below the model's floor in each column. Tables are cached on
disk per map, candidates and model version (``<cache>/plume/``).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Protocol

import numpy as np

from knowledge.mixing import TurbulentMixing, matched_diffusivity_m2ps
from knowledge.plume import PlumeParams, _array_digest, load_plume_table
from swarm.errors import DDPMCheckpointError, UnknownNameError
from world.cache import content_key, default_cache_dir, load_arrays, save_arrays
from world.flow import WindField
from world.maps import MapSpec

log = logging.getLogger(__name__)


class PlumeTableModel(Protocol):
    """ĉ(x | S = i) for every plume cell x and candidate i, as a table."""

    name: str

    params: PlumeParams  # the plume grid (``params.cell_size_m``) the table is on

    def table(
        self,
        spec: MapSpec,
        wind: WindField,
        candidates_xy: np.ndarray,
        mixing: TurbulentMixing,
        *,
        cache_dir: str | Path | None = None,
    ) -> np.ndarray:
        """(ny·nx, N_e) float32 on the plume grid of ``params.cell_size_m``, for the map, wind and
        turbulent mixing the robots assume (a model that learnt its own mixing ignores ``mixing``)."""
        ...


class ExactPlume:
    """The finite-volume steady ADE (knowledge/plume.py) with K matched to the assumed mixing."""

    name = "exact"

    def __init__(self, params: PlumeParams = PlumeParams()):
        self.params = params

    def table(
        self,
        spec: MapSpec,
        wind: WindField,
        candidates_xy: np.ndarray,
        mixing: TurbulentMixing,
        *,
        cache_dir: str | Path | None = None,
    ) -> np.ndarray:
        k = matched_diffusivity_m2ps(wind, mixing, self.params)
        return load_plume_table(
            wind,
            candidates_xy,
            self.params,
            1.0,
            diffusivity_m2ps=k,
            key_parts=(spec.content_hash(), "matched"),
            label=spec.name,
            cache_dir=cache_dir,
        )


class DDPMPlume:
    """The trained U-Net (knowledge/ddpm.py); by default the committed checkpoint of the built-in maps.

    The seed authors' inputs read only the map (labels, distances, inlet speeds) and the candidates;
    a checkpoint with wind channels also reads the map's wind. The table is cached under a key of
    the checkpoint file's sha256, the map, the wind and the candidates.
    """

    name = "ddpm"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        batch: int = 64,
        threads: int = 1,
        params: PlumeParams = PlumeParams(),
    ):
        from knowledge.ddpm import DEFAULT_CHECKPOINT

        self.params = params  # the checkpoint must predict on this grid (checked on every table)

        self.checkpoint = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        self.batch = batch
        self.threads = threads

    def table(
        self,
        spec: MapSpec,
        wind: WindField,
        candidates_xy: np.ndarray,
        mixing: TurbulentMixing | None = None,
        *,
        cache_dir: str | Path | None = None,
    ) -> np.ndarray:
        """The table the checkpoint predicts; ``mixing`` is not read (the network learnt the
        mixing of its training data)."""
        from knowledge.ddpm import DDPM_VERSION, ddpm_table, file_sha256, load_checkpoint

        if not self.checkpoint.exists():
            raise DDPMCheckpointError(self.checkpoint, "no such checkpoint (retrain with gsl-train-plume)")
        try:
            import torch
        except ImportError:
            raise DDPMCheckpointError(
                self.checkpoint, "the ddpm plume model needs torch: pip install -e '.[ddpm]' (docs/plume-model.md)"
            ) from None
        cands = np.asarray(candidates_xy, dtype=float).reshape(-1, 2)
        key = content_key(
            DDPM_VERSION,
            file_sha256(self.checkpoint),
            spec.content_hash(),
            _array_digest(cands),
            _array_digest(wind.u_face_mps),
            _array_digest(wind.v_face_mps),
        )
        path = default_cache_dir(cache_dir) / "plume" / f"{spec.name}-ddpm-{key[:16]}.npz"
        cached = load_arrays(path, key)
        if cached is not None and "table" in cached:
            return self._on_grid(cached["table"], spec)
        t0 = time.perf_counter()
        saved = torch.get_num_threads()
        torch.set_num_threads(self.threads)  # one core by default: missions run beside other work
        try:
            table = ddpm_table(load_checkpoint(self.checkpoint), spec, cands, self.batch, wind=wind)
        finally:
            torch.set_num_threads(saved)
        self._on_grid(table, spec)
        save_arrays(path, key, {"table": table})
        log.info(
            "ddpm table %s built (%d x %d) in %.1f s and cached at %s",
            spec.name,
            *table.shape,
            time.perf_counter() - t0,
            path,
        )
        return table

    def _on_grid(self, table: np.ndarray, spec: MapSpec) -> np.ndarray:
        """``table``, once its rows are the cells of the plume grid ``params`` names (the key of a
        cached table does not hold the grid, the checkpoint's config does)."""
        ny, nx = round(spec.height_m / self.params.cell_size_m), round(spec.width_m / self.params.cell_size_m)
        if table.shape[0] != ny * nx:
            grid = f"the {self.params.cell_size_m} m plume grid of {spec.name}"
            raise DDPMCheckpointError(self.checkpoint, f"its table has {table.shape[0]} rows, {grid} has {ny * nx}")
        return table


PLUME_MODELS: dict[str, type] = {"exact": ExactPlume, "ddpm": DDPMPlume}
DEFAULT_PLUME_MODEL = "exact"


def plume_model(name: str, **kwargs) -> PlumeTableModel:
    """The registered model ``name`` (``exact`` or ``ddpm``); an unknown name is an
    UnknownNameError (a GslError and a KeyError)."""
    try:
        cls = PLUME_MODELS[name]
    except KeyError:
        raise UnknownNameError("plume model", name, tuple(PLUME_MODELS)) from None
    return cls(**kwargs)
