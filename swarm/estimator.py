"""Rank-based source term estimation (paper §3.1, eqs. 4–7): a local log-belief over candidate source
cells from one robot's (or a pooled) measurement history, updated exactly and incrementally."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from swarm.fusion import normalize_log  # noqa: F401 - also this module's normalize_log

TEMPER_MODES = ("none", "autocorr")


@dataclass(frozen=True)
class EstimatorParams:
    """Constants of the rank likelihood.

    sigma_m2, sigma_e2: measurement and model variance of a rank difference (eq. 6); only their sum
    matters. Defaults give σ² = 0.3 in all, tuned on full missions together with the mid-ranks and
    the rank tolerance below (docs/sensor-estimator.md §3b). With the paper's ranks the tuned value
    was 0.5 (docs/robot-core.md); smaller values declare after a few iterations on a wrong cell,
    because 1 Hz readings of a sensor with a 16 s decay are far from independent.
    lag_aware: pass each candidate's predictions along the path through the sensor's first-order
    lag (tau_rise_s while the prediction rises, tau_decay_s while it falls, exact exponential over
    sample_period_s) before ranking. Off = the paper.
    rank_ties: "max" = the paper's EDF rank #{j: x_j ≤ x_t}/N (a tie group gets its largest rank);
    "mid" = the mid-rank (#{j: x_j ≤ x_t} + #{j: x_j < x_t})/(2N), for measurements and predictions.
    rank_tolerance: δ ≥ 0, the relative model error below which two predictions of one candidate
    count as equal when ranked: ĉ_j ranks at or below ĉ_t when ĉ_j ≤ (1 + δ)·ĉ_t, and strictly below
    when (1 + δ)·ĉ_j < ĉ_t. A candidate whose predictions along the path vary by less than δ then
    gets the same rank everywhere (0.5 with "mid": no information either way) instead of ranks set
    by differences the steady model cannot resolve. 0 = the paper (docs/sensor-estimator.md §3b).
    The paper's ranks at the earlier defaults: rank_ties="max", rank_tolerance=0, sigma_m2 =
    sigma_e2 = 0.25.
    """

    sigma_m2: float = 0.15
    sigma_e2: float = 0.15
    lag_aware: bool = False
    tau_rise_s: float = 2.96
    tau_decay_s: float = 15.71
    sample_period_s: float = 1.0
    rank_ties: str = "mid"
    rank_tolerance: float = 0.3
    # "none" = the paper: every reading counts as independent. "autocorr" divides the
    # log-likelihood by the integrated autocorrelation time of the rank residuals of the best
    # candidate (readings along a path, and readings at one parked spot, share model error), so
    # N correlated readings weigh as N / τ independent ones (docs/sensor-estimator.md §3d)
    temper: str = "autocorr"
    # the learning rate is τ^-temper_exponent: 1 counts N correlated readings as N / τ; below 1
    # trusts them more (the exponent is chosen on the dev seeds for the 90 % region's coverage)
    temper_exponent: float = 0.35

    def __post_init__(self):
        for name in ("sigma_m2", "sigma_e2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"EstimatorParams.{name} must be finite and >= 0, got {value!r}")
        if not self.variance > 0:
            raise ValueError("EstimatorParams: sigma_m2 + sigma_e2 must be > 0")
        for name in ("tau_rise_s", "tau_decay_s", "sample_period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"EstimatorParams.{name} must be finite and > 0, got {value!r}")
        if self.rank_ties not in ("max", "mid"):
            raise ValueError(f"EstimatorParams.rank_ties must be 'max' or 'mid', got {self.rank_ties!r}")
        if self.temper not in TEMPER_MODES:
            raise ValueError(f"EstimatorParams.temper must be one of {', '.join(TEMPER_MODES)}, got {self.temper!r}")
        if not (math.isfinite(self.temper_exponent) and 0 <= self.temper_exponent <= 1):
            raise ValueError(f"EstimatorParams.temper_exponent must be in [0, 1], got {self.temper_exponent!r}")
        if not (math.isfinite(self.rank_tolerance) and self.rank_tolerance >= 0):
            raise ValueError(f"EstimatorParams.rank_tolerance must be finite and >= 0, got {self.rank_tolerance!r}")

    @property
    def paper_ranks(self) -> bool:
        """True when ranks are the paper's plain EDF (max ties, no tolerance)."""
        return self.rank_ties == "max" and self.rank_tolerance == 0.0

    @property
    def rank_scale(self) -> int:
        """Integer counts are this many times N times the rank (2 for mid-ranks)."""
        return 2 if self.rank_ties == "mid" else 1

    @property
    def variance(self) -> float:
        """σ_M² + σ_E²."""
        return self.sigma_m2 + self.sigma_e2

    @property
    def lag_gains(self) -> tuple[float, float]:
        """(rise, decay) gains 1 − exp(−Δt/τ) of the prediction lag."""
        return (
            1.0 - math.exp(-self.sample_period_s / self.tau_rise_s),
            1.0 - math.exp(-self.sample_period_s / self.tau_decay_s),
        )


def lag_step(previous: np.ndarray | None, predictions: np.ndarray, params: EstimatorParams) -> np.ndarray:
    """One step of the prediction lag: (N_e,) float64 state after the sample ``predictions`` (N_e,).

    The first sample of a path (``previous`` None) starts the filter settled at that value, like a
    sensor that has sat at the start position. Rising uses tau_rise_s, as gas arriving does.
    """
    x = np.asarray(predictions, dtype=np.float64)
    if previous is None:
        return x.copy()
    gain_rise, gain_decay = params.lag_gains
    gain = np.where(x > previous, gain_rise, gain_decay)
    return previous + (x - previous) * gain


def lag_predictions(predictions: np.ndarray, params: EstimatorParams, streams: np.ndarray | None = None) -> np.ndarray:
    """Lagged predictions (N, N_e) float32 for predictions (N, N_e) along the paths; ``streams`` (N,)
    says which path (robot) each row belongs to, rows of one stream in time order."""
    predictions = np.asarray(predictions)
    streams = np.zeros(predictions.shape[0], dtype=np.int64) if streams is None else np.asarray(streams)
    state: dict[int, np.ndarray] = {}
    out = np.empty(predictions.shape, dtype=np.float32)
    for t in range(predictions.shape[0]):
        key = int(streams[t])
        state[key] = lag_step(state.get(key), predictions[t], params)
        out[t] = state[key]
    return out


def full_log_likelihood(
    z: np.ndarray, predictions: np.ndarray, params: EstimatorParams, streams: np.ndarray | None = None
) -> np.ndarray:
    """Reference log-likelihood (N_e,) recomputed from scratch (eqs. 4–6), tempered as
    ``RankEstimator.log_likelihood`` is.

    z: (N,) measurements; predictions: (N, N_e) ĉ_t(i) at the same positions (lagged first when
    params.lag_aware; ``streams`` as in lag_predictions). Ranks use the ≤ count, so ties are exact:
    z̃_t = #{j: z_j ≤ z_t}/N via sort + searchsorted(side='right'), and likewise per candidate.
    """
    z = np.asarray(z, dtype=np.float64).reshape(-1)
    predictions = np.asarray(predictions)
    if predictions.ndim != 2 or predictions.shape[0] != z.shape[0]:
        raise ValueError(f"predictions must be (N, N_e) with N = {z.shape[0]}, got {predictions.shape}")
    n = z.shape[0]
    if n == 0:
        return np.zeros(predictions.shape[1])
    c_hat = lag_predictions(predictions, params, streams) if params.lag_aware else predictions.astype(np.float32)
    z_rank = rank_counts(z, 1.0, params.rank_ties == "mid") / (params.rank_scale * n)
    g = 1.0 + params.rank_tolerance
    total = np.empty(c_hat.shape[1])
    c_ranks = np.empty(c_hat.shape)
    for i in range(c_hat.shape[1]):
        c_ranks[:, i] = rank_counts(c_hat[:, i], g, params.rank_ties == "mid") / (params.rank_scale * n)
        total[i] = np.sum((c_ranks[:, i] - z_rank) ** 2)
    ell = -0.5 * total / params.variance
    if params.temper == "autocorr":
        gap = z_rank - c_ranks[:, int(np.argmin(total))]
        order = np.argsort(np.zeros(n, dtype=np.int64) if streams is None else np.asarray(streams), kind="stable")
        tau = integrated_autocorrelation(gap[order])
        ell = ell / tau**params.temper_exponent
    return ell


def rank_counts(x: np.ndarray, g: float = 1.0, mid: bool = False) -> np.ndarray:
    """(N,) int64 rank counts of x (N,): #{j: x_j ≤ g·x_t}, plus #{j: g·x_j < x_t} when ``mid``.

    Values are compared in float64 (float32 predictions are exact there); g = 1 + rank_tolerance.
    """
    x = np.asarray(x).astype(np.float64)
    s = np.sort(x)
    up = np.searchsorted(s, x * g, side="right")
    if not mid:
        return up.astype(np.int64)
    return (up + np.searchsorted(s * g, x, side="left")).astype(np.int64)


# add_many re-ranks from scratch instead of updating when K > this × log2(N): past it a re-sort is
# cheaper than K incremental insertions (measured in docs/benchmarks-estimator.md)
_REBUILD_FACTOR = 8.0


@numba.njit(inline="always", cache=True)
def _squared_rank_gap(m: np.ndarray, counts: np.ndarray, n: int):
    """Σ_t (m_t − counts_t)² over the first ``n`` samples (exact, in integers)."""
    s = 0
    for t in range(n):
        d = m[t] - counts[t]
        s += d * d
    return s


@numba.njit(cache=True)
def _add_measurements(z: np.ndarray, m: np.ndarray, n0: int, k_new: int) -> None:
    # m[t] = #{j: z_j ≤ z_t}; each new z_n bumps older counts by (z_n ≤ z_t) and counts itself
    for n in range(n0, n0 + k_new):
        zn = z[n]
        own = 1
        for t in range(n):
            m[t] += zn <= z[t]
            own += z[t] <= zn
        m[n] = own


@numba.njit(parallel=True, cache=True)
def _add_predictions(
    c_hat: np.ndarray, cnt: np.ndarray, m: np.ndarray, ssq: np.ndarray, new: np.ndarray, n0: int
) -> None:
    # candidate-major rows: one pass over row i reads ĉ (4 B) and updates cnt (2 × 4 B) per sample;
    # a batch of K new samples re-walks the row while it is still in L1, so DRAM sees one pass
    k_new = new.shape[0]
    n_total = n0 + k_new
    for i in numba.prange(c_hat.shape[0]):
        row_c = c_hat[i]
        row_n = cnt[i]
        for k in range(k_new):
            n = n0 + k
            p = new[k, i]
            row_c[n] = p
            own = 1
            for t in range(n):
                q = row_c[t]
                row_n[t] += p <= q
                own += q <= p
            row_n[n] = own
        ssq[i] = _squared_rank_gap(m, row_n, n_total)


@numba.njit(parallel=True, cache=True)
def _rank_predictions(c_hat: np.ndarray, cnt: np.ndarray, m: np.ndarray, ssq: np.ndarray, n: int) -> None:
    # from scratch: cnt[i, t] = #{j: ĉ_j(i) ≤ ĉ_t(i)} is one past the end of ĉ_t(i)'s tie group in
    # sorted order
    for i in numba.prange(c_hat.shape[0]):
        row_c = c_hat[i, :n]
        row_n = cnt[i]
        order = np.argsort(row_c)
        end = n
        for k in range(n - 1, -1, -1):
            if k < n - 1 and row_c[order[k]] != row_c[order[k + 1]]:
                end = k + 1
            row_n[order[k]] = end
        ssq[i] = _squared_rank_gap(m, row_n, n)


@numba.njit(cache=True)
def _add_measurements_general(z: np.ndarray, m: np.ndarray, n0: int, k_new: int, mid: bool) -> None:
    # as _add_measurements; with mid, each count also adds #{j: z_j < z_t}
    for n in range(n0, n0 + k_new):
        zn = z[n]
        own = 1
        for t in range(n):
            zt = z[t]
            m[t] += zn <= zt
            own += zt <= zn
            if mid:
                m[t] += zn < zt
                own += zt < zn
        m[n] = own


@numba.njit(parallel=True, cache=True)
def _add_predictions_general(
    c_hat: np.ndarray, cnt: np.ndarray, m: np.ndarray, ssq: np.ndarray, new: np.ndarray, n0: int, g: float, mid: bool
) -> None:
    # as _add_predictions with the tolerant comparisons of rank_counts: x_j ≤ g·x_t (and g·x_j < x_t)
    k_new = new.shape[0]
    n_total = n0 + k_new
    for i in numba.prange(c_hat.shape[0]):
        row_c = c_hat[i]
        row_n = cnt[i]
        for k in range(k_new):
            n = n0 + k
            p = np.float64(new[k, i])
            row_c[n] = new[k, i]
            pg = p * g
            own: int | np.signedinteger = 1  # adding the np.bool comparisons makes it a NumPy integer
            for t in range(n):
                q = np.float64(row_c[t])
                qg = q * g
                row_n[t] += p <= qg
                own += q <= pg
                if mid:
                    row_n[t] += pg < q
                    own += qg < p
            row_n[n] = own
        ssq[i] = _squared_rank_gap(m, row_n, n_total)


@numba.njit(parallel=True, cache=True)
def _rank_predictions_general(
    c_hat: np.ndarray, cnt: np.ndarray, m: np.ndarray, ssq: np.ndarray, n: int, g: float, mid: bool
) -> None:
    for i in numba.prange(c_hat.shape[0]):
        row = c_hat[i, :n].astype(np.float64)
        srt = np.sort(row)
        up = np.searchsorted(srt, row * g, side="right")
        if mid:
            up += np.searchsorted(srt * g, row, side="left")
        cnt[i, :n] = up
        ssq[i] = _squared_rank_gap(m, up, n)


class RankEstimator:
    """Exact incremental rank likelihood over N_e candidates (eqs. 4–7).

    State: ĉ (N_e, N_max) float32 and cnt (N_e, N_max) int32, candidate-major, where
    cnt[i, t] = #{j: ĉ_j(i) ≤ ĉ_t(i)}; m (N_max,) int32 with m[t] = #{j: z_j ≤ z_t}; and
    S_i = Σ_t (m_t − cnt[i, t])² as int64 (exact). Then ℓ_i = −S_i / (2 (σ_M² + σ_E²) N²).
    Capacity doubles as the history grows. The untempered likelihood is order-free (ranks are);
    the tempering's correlation time follows arrival order (each robot's readings in time order),
    and with lag_aware each stream's samples must arrive in its own time order.
    """

    def __init__(
        self,
        n_candidates: int,
        params: EstimatorParams = EstimatorParams(),
        log_prior: np.ndarray | None = None,
        capacity: int = 64,
    ):
        if n_candidates < 1:
            raise ValueError(f"n_candidates must be >= 1, got {n_candidates}")
        self.n_candidates = int(n_candidates)
        self.params = params
        if log_prior is None:
            self._log_prior = np.full(self.n_candidates, -math.log(self.n_candidates))
        else:
            prior = np.asarray(log_prior, dtype=np.float64).reshape(-1)
            if prior.shape != (self.n_candidates,):
                raise ValueError(f"log_prior must be ({self.n_candidates},), got {prior.shape}")
            if np.any(np.isnan(prior)) or np.any(prior == np.inf) or not np.any(np.isfinite(prior)):
                raise ValueError("log_prior must be finite or -inf, with at least one finite entry")
            self._log_prior = prior.copy()
        capacity = max(1, int(capacity))
        self._c_hat = np.zeros((self.n_candidates, capacity), dtype=np.float32)
        self._cnt = np.zeros((self.n_candidates, capacity), dtype=np.int32)
        self._z = np.zeros(capacity, dtype=np.float64)
        self._m = np.zeros(capacity, dtype=np.int32)
        self._ssq = np.zeros(self.n_candidates, dtype=np.int64)
        self._streams = np.zeros(capacity, dtype=np.int64)  # which robot's path each sample is on
        self._n = 0
        self._lag_state: dict[int, np.ndarray] = {}
        self._evidence_weight = 1.0  # the gas readings' weight (set_evidence_weight)

    @property
    def n_samples(self) -> int:
        return self._n

    @property
    def measurements(self) -> np.ndarray:
        """(N,) the measurements added so far, in order of arrival."""
        return self._z[: self._n].copy()

    def ranked_predictions(self) -> np.ndarray:
        """(N, N_e) float32: the predictions as ranked (lagged when lag_aware)."""
        return self._c_hat[:, : self._n].T.copy()

    def add(self, z: float, predictions: np.ndarray, stream: int = 0) -> None:
        """Add one measurement z and the (N_e,) predictions ĉ(x | S = i) at its position."""
        self.add_many(np.array([z], dtype=np.float64), np.asarray(predictions).reshape(1, -1), stream=stream)

    def add_many(self, z: np.ndarray, predictions: np.ndarray, stream: int = 0) -> None:
        """Add K measurements (K,) with their predictions (K, N_e), in time order for ``stream``."""
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        predictions = np.asarray(predictions)
        if predictions.ndim != 2 or predictions.shape != (z.shape[0], self.n_candidates):
            raise ValueError(f"predictions must be ({z.shape[0]}, {self.n_candidates}), got {predictions.shape}")
        if not np.all(np.isfinite(z)):
            raise ValueError("measurements must be finite")
        if not np.all(np.isfinite(predictions)):
            raise ValueError("predictions must be finite")
        k_new = z.shape[0]
        if k_new == 0:
            return
        if self.params.lag_aware:
            new = np.empty((k_new, self.n_candidates), dtype=np.float32)
            state = self._lag_state.get(stream)
            for k in range(k_new):
                state = lag_step(state, predictions[k], self.params)
                new[k] = state
            assert state is not None  # k_new >= 1: the loop ran
            self._lag_state[stream] = state
        else:
            new = np.ascontiguousarray(predictions, dtype=np.float32)
        self._reserve(self._n + k_new)
        n0 = self._n
        n_total = n0 + k_new
        self._z[n0:n_total] = z
        self._streams[n0:n_total] = stream
        paper = self.params.paper_ranks
        mid = self.params.rank_ties == "mid"
        g = 1.0 + self.params.rank_tolerance
        if k_new > _REBUILD_FACTOR * math.log2(n_total):
            # K new samples cost O(K·N) per candidate incrementally, a re-sort O(N log N): same counts
            self._c_hat[:, n0:n_total] = new.T
            zs = self._z[:n_total]
            self._m[:n_total] = rank_counts(zs, 1.0, mid)
            if paper:
                _rank_predictions(self._c_hat, self._cnt, self._m, self._ssq, n_total)
            else:
                _rank_predictions_general(self._c_hat, self._cnt, self._m, self._ssq, n_total, g, mid)
        elif paper:
            _add_measurements(self._z, self._m, n0, k_new)
            _add_predictions(self._c_hat, self._cnt, self._m, self._ssq, new, n0)
        else:
            _add_measurements_general(self._z, self._m, n0, k_new, mid)
            _add_predictions_general(self._c_hat, self._cnt, self._m, self._ssq, new, n0, g, mid)
        self._n = n_total

    def _reserve(self, needed: int) -> None:
        capacity = self._z.shape[0]
        if needed <= capacity:
            return
        while capacity < needed:
            capacity *= 2
        n = self._n
        for name in ("_c_hat", "_cnt"):
            old = getattr(self, name)
            grown = np.zeros((self.n_candidates, capacity), dtype=old.dtype)
            grown[:, :n] = old[:, :n]
            setattr(self, name, grown)
        for name in ("_z", "_m", "_streams"):
            old = getattr(self, name)
            grown = np.zeros(capacity, dtype=old.dtype)
            grown[:n] = old[:n]
            setattr(self, name, grown)

    def set_evidence_weight(self, weight: float) -> None:
        """Weigh the gas readings' log-likelihood by ``weight`` in (0, 1]: the model's predictions
        are trusted less when other evidence says the model is wrong (the wind fit,
        swarm/wind_weighting.py). 1 (the default) leaves the likelihood as it is."""
        if not (math.isfinite(weight) and 0.0 < weight <= 1.0):
            raise ValueError(f"evidence weight must be in (0, 1], got {weight!r}")
        self._evidence_weight = float(weight)

    def log_likelihood(self) -> np.ndarray:
        """(N_e,) ℓ_i (eq. 6, up to a constant), divided by :meth:`correlation_time` when
        tempered and × the evidence weight when one is set; zeros before the first sample."""
        if self._n == 0:
            return np.zeros(self.n_candidates)
        scaled_n = float(self.params.rank_scale * self._n)
        ell = -self._ssq.astype(np.float64) / (2.0 * self.params.variance * scaled_n**2)
        if self.params.temper == "autocorr":
            ell = ell / self.correlation_time() ** self.params.temper_exponent
        if self._evidence_weight != 1.0:
            ell = ell * self._evidence_weight
        return ell

    def residuals(self, candidate: int | None = None) -> np.ndarray:
        """(N,) rank residuals z̃_t − c̃_t(i) for candidate i (default: the one with the smallest
        rank gap, the maximum-likelihood candidate), stream by stream in stream order and each
        stream in its arrival (time) order — so every robot that pools the same readings
        (Measurement Aggregation), whatever order they reached it in, gets the same series."""
        i = int(np.argmin(self._ssq)) if candidate is None else int(candidate)
        n = self._n
        order = np.argsort(self._streams[:n], kind="stable")
        gap = self._m[:n].astype(np.float64) - self._cnt[i, :n]
        return gap[order] / float(self.params.rank_scale * n)

    def model_fit(self) -> float | None:
        """The Spearman rank correlation, in [-1, 1], of the readings with the predictions of the
        maximum-likelihood candidate (of every model, for an ensemble): near 1 when some candidate
        of the model explains the readings' order, near 0 when none does better than chance. None
        before three readings or when either ranking is constant."""
        n = self._n
        if n < 3:
            return None
        i = int(np.argmin(self._ssq))
        a = self._m[:n].astype(np.float64)
        b = self._cnt[i, :n].astype(np.float64)
        a, b = a - a.mean(), b - b.mean()
        den = math.sqrt(float(a @ a) * float(b @ b))
        if den == 0.0:
            return None
        return max(-1.0, min(1.0, float(a @ b) / den))

    def correlation_time(self) -> float:
        """τ ≥ 1: the integrated autocorrelation time of the maximum-likelihood candidate's
        residuals (readings per independent reading; :func:`integrated_autocorrelation`)."""
        return integrated_autocorrelation(self.residuals())

    def log_belief(self) -> np.ndarray:
        """(N_e,) normalized log b_i = ℓ_i + log P(S = i) − logsumexp (eq. 7)."""
        return normalize_log(self.log_likelihood() + self._log_prior)

    def log_prior(self) -> np.ndarray:
        """(N_e,) the normalized log prior (what a robot knows before any reading)."""
        return normalize_log(self._log_prior)


class EnsembleEstimator(RankEstimator):
    """The rank likelihood over (model, cell) pairs of a K-model prediction table
    (swarm.grids.PredictionTable with ``model_log_prior``): candidate k·N_e + i means "the source
    is cell i and plume model k is right". Its beliefs are over cells: the joint posterior summed
    over the models (a Bayesian average over the models, each weighted by how well it explains the
    readings), so everything downstream — fusion, allocation, the credible region, the wire — sees
    N_e cells as with one model."""

    def __init__(
        self,
        n_cells: int,
        model_log_prior: np.ndarray,
        params: EstimatorParams = EstimatorParams(),
        capacity: int = 64,
    ):
        weights = np.asarray(model_log_prior, dtype=np.float64).reshape(-1)
        self.n_cells, self.n_models = int(n_cells), weights.shape[0]
        joint = np.repeat(weights, self.n_cells) - math.log(self.n_cells)
        super().__init__(self.n_cells * self.n_models, params, log_prior=joint, capacity=capacity)
        self._model_evidence = np.zeros(self.n_models)  # evidence on the models besides the gas readings

    def set_model_evidence(self, log_likelihood: np.ndarray) -> None:
        """(K,) a log-likelihood of each model from evidence other than the gas readings (the
        anemometer's, swarm/wind_weighting.py), added to every cell of that model."""
        ell = np.asarray(log_likelihood, dtype=np.float64).reshape(-1)
        if ell.shape != (self.n_models,) or not np.all(np.isfinite(ell)):
            raise ValueError(f"model evidence must be ({self.n_models},) and finite, got {ell!r}")
        self._model_evidence = ell - ell.max()

    def _joint(self) -> np.ndarray:
        return normalize_log(self.log_likelihood() + self._log_prior + np.repeat(self._model_evidence, self.n_cells))

    def _marginal(self, log_joint: np.ndarray) -> np.ndarray:
        a = log_joint.reshape(self.n_models, self.n_cells)
        top = np.max(a, axis=0)
        finite = np.isfinite(top)
        out = np.full(self.n_cells, -np.inf)
        out[finite] = top[finite] + np.log(np.sum(np.exp(a[:, finite] - top[finite]), axis=0))
        return normalize_log(out)

    def log_belief(self) -> np.ndarray:
        """(N_e,) log belief over cells, the models summed out."""
        return self._marginal(self._joint())

    def log_prior(self) -> np.ndarray:
        return self._marginal(super().log_prior())

    def model_posterior(self) -> np.ndarray:
        """(K,) the posterior probability of each model (summed over cells)."""
        a = self._joint().reshape(self.n_models, self.n_cells)
        return np.exp(a).sum(axis=1)


def integrated_autocorrelation(x: np.ndarray) -> float:
    """τ = 1 + 2 Σ_k ρ_k of a series (N,), summed over Geyer's initial positive sequence (pairs
    ρ_2j + ρ_2j+1 while positive), clipped to [1, N]; 1 for fewer than 4 samples or a constant
    series. N readings then carry about N / τ readings' worth of independent evidence."""
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    if n < 4:
        return 1.0
    d = x - x.mean()
    var = float(d @ d)
    if var <= 0.0:
        return 1.0
    size = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(d, size)
    rho = np.fft.irfft(f * np.conj(f), size)[:n] / var
    tau = -1.0  # Σ over pairs Γ_j = ρ_2j + ρ_2j+1 from j = 0: τ = −1 + 2 Σ Γ_j
    for j in range(n // 2):
        pair = rho[2 * j] + rho[2 * j + 1]
        if pair <= 0.0:
            break
        tau += 2.0 * pair
    return float(min(max(tau, 1.0), n))
