"""Belief fusion: the product of experts over the robots' local beliefs, kept in log space."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from swarm.grids import BeliefGrid

# the one check of a log-belief (NaN, +inf, no finite entry), shared with the belief codecs
from swarm.wire.logbelief import check_log_belief as _check_log_belief


def _logsumexp(a: np.ndarray) -> float:
    peak = a.max()
    return float(peak + np.log(np.sum(np.exp(a - peak))))


def normalize_log(log_b: np.ndarray) -> np.ndarray:
    """Shift a log belief (N_e,) so its probabilities sum to 1; −inf cells stay −inf.

    Raises ValueError when every cell is −inf, or on NaN / +inf.
    """
    a = _check_log_belief(log_b)
    return a - _logsumexp(a)


def fuse(log_beliefs: Sequence[np.ndarray]) -> np.ndarray:
    """Product of experts (paper eq. 8), b_k(i) ∝ Π_m b_k^m(i), as a normalized sum of log beliefs.

    log_beliefs: M arrays (N_e,), each a log belief (normalized or not). They are summed one by
    one in the given order, so every robot that fuses the same beliefs in the same order gets a
    bit-identical result. Returns the normalized (N_e,) log belief.

    Raises ValueError when there is nothing to fuse, the shapes differ, or no cell keeps a
    non-zero probability in every belief (the experts have vetoed every cell).
    """
    if len(log_beliefs) == 0:
        raise ValueError("fuse: no beliefs to fuse")
    arrays = [_check_log_belief(b, f"belief {k}") for k, b in enumerate(log_beliefs)]
    total = arrays[0].copy()
    for k, b in enumerate(arrays[1:], start=1):
        if b.shape != total.shape:
            raise ValueError(f"fuse: belief {k} has shape {b.shape}, belief 0 has {total.shape}")
        total += b
    if not np.isfinite(total).any():
        raise ValueError("fuse: the beliefs share no cell of non-zero probability")
    return normalize_log(total)


def probabilities(log_b: np.ndarray) -> np.ndarray:
    """The (N_e,) probabilities of a log belief; sums to 1, exact zeros where log b = −inf."""
    return np.exp(normalize_log(log_b))


def entropy_nats(log_b: np.ndarray) -> float:
    """Shannon entropy −Σ b log b in nats; zero-probability cells contribute 0."""
    n = normalize_log(log_b)
    b = np.exp(n)
    keep = b > 0.0
    return float(max(0.0, -np.sum(b[keep] * n[keep])))


def credible_region(log_b: np.ndarray, mass: float = 0.9) -> np.ndarray:
    """Indices (K,) of the highest-density credible region: the fewest cells, most probable first
    (ties to the lower index), whose probabilities sum to at least ``mass`` in (0, 1]."""
    if not 0.0 < mass <= 1.0:
        raise ValueError(f"credible mass must be in (0, 1], got {mass}")
    p = probabilities(log_b)
    order = np.argsort(-p, kind="stable")
    total = np.cumsum(p[order])
    k = int(np.searchsorted(total, mass * total[-1] - 1e-12)) + 1
    return np.sort(order[: min(k, p.size)])


def spread_belief(log_b: np.ndarray, grid: BeliefGrid, sigma_m: float) -> np.ndarray:
    """The (N_e,) normalized log belief convolved with an isotropic Gaussian of ``sigma_m`` over the
    grid's cells (mass spread onto non-candidate cells is dropped, the rest renormalized): where
    the source is when the cell a plume model points to is off by about ``sigma_m``. σ ≤ 0: the
    belief, normalized."""
    if not sigma_m > 0.0:
        return normalize_log(log_b)
    from scipy import ndimage  # only here: a robot process without a spread never loads SciPy

    image = grid.to_image(probabilities(log_b), fill=0.0)
    spread = ndimage.gaussian_filter(image, sigma_m / grid.cell_size_m, mode="constant", truncate=4.0)
    p = np.maximum(spread[grid.free], 0.0)
    with np.errstate(divide="ignore"):
        return normalize_log(np.log(p))


def map_index(log_b: np.ndarray) -> int:
    """Index of the maximum a-posteriori cell; ties go to the lowest index."""
    return int(np.argmax(_check_log_belief(log_b)))


FusionRule = Callable[[Sequence[np.ndarray]], np.ndarray]
"""A fusion rule: M log beliefs (N_e,) in a fixed order -> one normalized (N_e,) log belief."""

FUSION_RULES: Mapping[str, FusionRule] = MappingProxyType({"product-of-experts": fuse})


# ------------------------------------------------------------------------- robust fusion
FUSION_MODES = ("poe", "floored", "robust")


@dataclass(frozen=True)
class FusionParams:
    """How a robot fuses the team's beliefs.

    ``poe`` is the paper's product of experts. ``floored`` first raises every expert's log-belief
    to at least (its maximum − ``floor_nats``), so that no single expert can veto a cell (a zero
    from a poisoned or broken robot becomes a penalty of ``floor_nats``). ``robust`` floors and
    then leaves out experts that disagree. Two experts disagree (``blame = "pairwise"``) when
    their Bhattacharyya overlap is below ``reject_overlap`` or one vetoes the other: it sits on
    its floor at the other's most probable cell or under ``reject_mass`` of its mass; the expert
    in the most disagreements goes (ties: the one that vetoes more, then the one that overlaps the
    rest less), one at a time while disagreements remain. ``blame = "product"`` is the earlier
    rule, which tests each expert against the product of the others instead (with one liar in
    three that product is half a lie, and it blamed honest robots). With ``sticky`` an expert left
    out in ``distrust_after`` iterations stays out (the robot remembers it, :class:`Reputation`;
    a poisoned or reversed robot does not become honest, while an honest robot whose early belief
    was wrong is not shut out for one bad look). Needs ≥ 3 experts; at most a minority is left
    out, the distrusted first.
    """

    mode: str = "poe"
    floor_nats: float = 20.0
    reject_overlap: float = 0.2  # robust: two experts overlapping less disagree (Gaussians ≈ 3.6 σ apart)
    reject_mass: float = 0.2  # robust: an expert on its floor under this much of another's mass vetoes it
    sticky: bool = True  # robust: an expert left out often enough stays out for the rest of the mission
    distrust_after: int = 2  # sticky: iterations an expert must have been left out before it stays out
    blame: str = "pairwise"  # robust: who goes: the most in pairwise disagreements, or ("product") the old rule

    def __post_init__(self):
        if self.mode not in FUSION_MODES:
            raise ValueError(f"fusion mode must be one of {', '.join(FUSION_MODES)}, got {self.mode!r}")
        if not self.floor_nats > 0:
            raise ValueError(f"floor_nats must be > 0, got {self.floor_nats}")
        if not 0 <= self.reject_overlap < 1:
            raise ValueError(f"reject_overlap must be in [0, 1), got {self.reject_overlap}")
        if not 0 < self.reject_mass <= 1:
            raise ValueError(f"reject_mass must be in (0, 1], got {self.reject_mass}")
        if self.blame not in ("product", "pairwise"):
            raise ValueError(f"blame must be product or pairwise, got {self.blame!r}")
        if self.distrust_after < 1:
            raise ValueError(f"distrust_after must be >= 1, got {self.distrust_after}")


def floored(log_b: np.ndarray, floor_nats: float) -> np.ndarray:
    """A log belief raised to at least (max − floor_nats) everywhere (−inf included)."""
    a = _check_log_belief(log_b)
    return np.maximum(a, a[np.isfinite(a)].max() - floor_nats)


def overlap(log_p: np.ndarray, log_q: np.ndarray) -> float:
    """Bhattacharyya coefficient Σ √(p q) of two log beliefs (normalized here), in [0, 1]."""
    lp, lq = normalize_log(log_p), normalize_log(log_q)
    return float(np.sum(np.exp(0.5 * (lp + lq))))


def _vetoes(expert: np.ndarray, other: np.ndarray, params: FusionParams) -> bool:
    """Whether ``expert`` sits on its floor at ``other``'s most probable cell or under
    ``reject_mass`` of its mass: it rules out what the other holds likely (a poisoned belief need
    only push the MAP half a metre away to defeat the team)."""
    on_floor = expert <= expert.max() - params.floor_nats + 1e-9
    if on_floor[int(np.argmax(other))]:
        return True
    return params.reject_mass < 1 and float(np.exp(normalize_log(other)[on_floor]).sum()) >= params.reject_mass


def _dissenters(experts: Sequence[np.ndarray], kept: Sequence[int], params: FusionParams) -> list[tuple[float, int]]:
    """(overlap with the others' product, index) of every kept expert that disagrees with the
    consensus of the other kept ones (``blame = "product"``): it vetoes their product, or
    overlaps it less than ``reject_overlap``."""
    scores = []
    for i in kept:
        others = fuse([experts[j] for j in kept if j != i])
        score = overlap(experts[i], others)
        if _vetoes(experts[i], others, params) or score < params.reject_overlap:
            scores.append((score, i))
    return scores


def _most_conflicted(experts: Sequence[np.ndarray], kept: Sequence[int], params: FusionParams) -> int | None:
    """The kept expert in the most pairwise conflicts (ties: the one that vetoes the most others,
    then the lowest mean overlap with the others, then the lower index), or None where no two
    kept experts conflict. Two experts conflict when their Bhattacharyya overlap is below
    ``reject_overlap`` or one vetoes the other. Pairwise, not against the others' product: with
    one liar in three the product of the liar and an honest robot is neither, and the other
    honest robot can overlap it least."""
    degree = dict.fromkeys(kept, 0)
    vetoes = dict.fromkeys(kept, 0)
    total = dict.fromkeys(kept, 0.0)
    for a, i in enumerate(kept):
        for j in kept[a + 1 :]:
            bc = overlap(experts[i], experts[j])
            total[i] += bc
            total[j] += bc
            ij, ji = _vetoes(experts[i], experts[j], params), _vetoes(experts[j], experts[i], params)
            vetoes[i] += ij
            vetoes[j] += ji
            if bc < params.reject_overlap or ij or ji:
                degree[i] += 1
                degree[j] += 1
    if not any(degree.values()):
        return None
    return min(kept, key=lambda i: (-degree[i], -vetoes[i], total[i], i))


def fuse_with(
    log_beliefs: Sequence[np.ndarray], params: FusionParams = FusionParams(), distrusted: Sequence[int] = ()
) -> tuple[np.ndarray, tuple[int, ...]]:
    """(fused normalized log belief, indices of the experts used) under ``params``. ``robust``
    leaves the ``distrusted`` experts out first, in the order given (a sticky rejection from earlier
    iterations, most evidenced first), at most a minority in all."""
    if params.mode == "poe":
        return fuse(log_beliefs), tuple(range(len(log_beliefs)))
    experts = [floored(b, params.floor_nats) for b in log_beliefs]
    kept = list(range(len(experts)))
    if params.mode == "robust" and len(experts) >= 3:
        max_out = (len(experts) - 1) // 2
        gone = list(dict.fromkeys(i for i in distrusted if i in kept))[:max_out]
        kept = [i for i in kept if i not in gone]
        max_out -= len(gone)
        if params.blame == "product":
            out = [i for _, i in sorted(_dissenters(experts, kept, params))][:max_out]
            kept = [i for i in kept if i not in out]
        else:  # the expert in the most conflicts goes, one at a time
            while max_out > 0 and (worst := _most_conflicted(experts, kept, params)) is not None:
                kept.remove(worst)
                max_out -= 1
    return fuse([experts[i] for i in kept]), tuple(kept)


class Reputation:
    """What robust fusion remembers across a mission's iterations: how often it has left each robot
    out, and so which robots it distrusts for good (``sticky``: left out in at least
    ``distrust_after`` iterations), most often left out first. The robots and the replay keep one
    each and update it the same way, so they agree."""

    def __init__(self, params: FusionParams):
        self.params = params
        self.left_out: dict[int, int] = {}  # robot id -> iterations robust fusion left it out

    def distrusted(self, ids: Sequence[int]) -> list[int]:
        """Indices into ``ids`` of the distrusted robots, most often left out first (ties: lower index)."""
        if not self.params.sticky:
            return []
        counts = [(-self.left_out.get(r, 0), k) for k, r in enumerate(ids)]
        return [k for c, k in sorted(counts) if -c >= self.params.distrust_after]

    def fuse(self, ids: Sequence[int], log_beliefs: Sequence[np.ndarray]) -> tuple[np.ndarray, tuple[int, ...]]:
        """:func:`fuse_with` the beliefs of robots ``ids`` under this reputation, then count who was
        left out; returns (fused log belief, the ids left out)."""
        fused, kept = fuse_with(log_beliefs, self.params, self.distrusted(ids))
        out = tuple(r for k, r in enumerate(ids) if k not in kept)
        for r in out:
            self.left_out[r] = self.left_out.get(r, 0) + 1
        return fused, out
