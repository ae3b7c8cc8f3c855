"""k-means (stage 4): scikit-learn's ``KMeans`` algorithm in torch, batched, on the data's device.

The reference clusters with ``sklearn.cluster.KMeans(n_clusters=k, random_state=0)``. This module
runs the same algorithm on every batch item independently:

- greedy k-means++ seeding: the first centre is drawn uniformly, each further one is the best of
  ``2 + int(ln k)`` candidates drawn with probability proportional to D^2 (the candidate that
  lowers the potential most). The uniform draws are numpy ``RandomState(seed)``'s, consumed in
  scikit-learn's order, so for the same data the same centres are picked;
- Lloyd iterations on the data centred on its mean, at most ``max_iter``, stopping when the labels
  do not change or when the summed squared centre shift is at most ``tol`` times the mean
  per-feature variance; after a tolerance stop the labels are recomputed from the final centres;
- an empty cluster takes the point farthest from its centre (that point leaves its own cluster's
  sum); if every point sits on its centre, the empty cluster moves onto the largest cluster.

Precisions are scikit-learn 1.5.2's for float32 data (the version the reference pins). Seeding:
squared distances in float64, rounded to float32; each potential is summed by numpy's BLAS on the
CPU with scikit-learn's own expression (``distances @ weights``); the sampling cumsum is float64.
A float32 BLAS sum is a few ulps off the exact one, and at 10^5-10^6 points that moves a draw to
the neighbouring point, so a float64 potential would pick other centres than scikit-learn's.
Lloyd steps run in float32 on the data's device; empty-cluster relocation runs in numpy, as
scikit-learn's (``argpartition`` of float32 distances). Labels agree with scikit-learn's except
where two distances tie within float32 rounding. ``kmeans_sklearn`` calls scikit-learn itself
(the optional ``sklearn`` extra).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable

import numpy as np
import torch

from otas_logs.config.preset import AlignmentConfig
from otas_logs.errors import PipelineConfigError, ShapeError

__all__ = ["CHUNK_ROWS", "cluster", "kmeans", "kmeans_plus_plus", "kmeans_sklearn", "local_trials"]

_WHOLE = [slice(None)]  # every point in one pass
CHUNK_ROWS = 1 << 17  # points per pass chunk: its float64 copy and (chunk, k) scores stay near 25 MB


def local_trials(k: int) -> int:
    """Candidates per centre in greedy k-means++ (scikit-learn's ``2 + int(log(k))``)."""
    return 2 + int(math.log(k))


@functools.lru_cache(maxsize=16)
def _draws(seed: int, k: int, n: int) -> tuple[int, np.ndarray]:
    """The first centre's index and the (k - 1, trials) uniforms of ``RandomState(seed)``."""
    state = np.random.RandomState(seed)
    weights = np.ones(n, dtype=np.float32)
    # RandomState.choice(n, p=...) as scikit-learn calls it: one uniform against the weights' CDF
    cdf = (weights / weights.sum()).astype(np.float64).cumsum()
    cdf /= cdf[-1]
    first = int(cdf.searchsorted(state.random_sample(), side="right"))
    trials = local_trials(k)
    uniforms = np.array([state.uniform(size=trials) for _ in range(k - 1)]).reshape(k - 1, trials)
    return min(first, n - 1), uniforms


def _chunks(n: int, rows: int) -> list[slice]:
    """Row slices of at most ``rows`` covering ``0..n`` (one slice when it fits: the plain path)."""
    return [slice(start, min(start + rows, n)) for start in range(0, n, max(1, rows))]


def _total(parts: Iterable[torch.Tensor]) -> torch.Tensor:
    """The sum of the chunks' partial results, in order."""
    return functools.reduce(torch.add, parts)


def _square_norms(x: torch.Tensor) -> torch.Tensor:
    return (x * x).sum(-1)


def _squared_distances(x: torch.Tensor, x_sq: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """(B, N, D) with its (B, N) squared norms, (B, M, D) points -> (B, M, N) squared distances."""
    d2 = (points * points).sum(-1)[..., None] - 2.0 * points @ x.transpose(1, 2) + x_sq[:, None, :]
    return d2.clamp_min_(0.0)


def kmeans_plus_plus(x: torch.Tensor, k: int, seed: int = 0, *, chunk_rows: int = CHUNK_ROWS) -> torch.Tensor:
    """Greedy k-means++ centres (B, k, D) of (B, N, D) points, in float64, as scikit-learn picks them.

    Distances are computed in float64 ``chunk_rows`` points at a time; the candidates' distances of
    one centre, (B, trials, N) float32, are held whole, as their potentials must be summed the way
    scikit-learn sums them (see the module)."""
    batch, n, _ = x.shape
    rows = torch.arange(batch, device=x.device)
    first, uniforms = _draws(seed, k, n)
    parts = _chunks(n, chunk_rows)

    def distances(points: torch.Tensor) -> torch.Tensor:  # (B, M, D) -> (B, M, N) float32
        out = torch.empty(batch, points.shape[1], n, dtype=torch.float32, device=x.device)
        for p in parts:  # float64 one chunk at a time, the points' norms too (none held for all N)
            chunk = x[:, p].double()
            out[..., p] = _squared_distances(chunk, _square_norms(chunk), points)
        return out

    centres = [x[:, first].double()]
    closest = distances(centres[0][:, None])[:, 0]  # (B, N)
    potential = _potentials(closest[:, None], first=True)[:, 0]  # (B,) float32 values, in float64
    draws = torch.from_numpy(uniforms).to(x.device)
    for j in range(1, k):
        targets = draws[j - 1][None, :] * potential[:, None]  # (B, trials)
        cumulative = torch.cumsum(closest, -1, dtype=torch.float64)
        candidates = torch.searchsorted(cumulative, targets).clamp_max_(n - 1)
        del cumulative
        points = x[rows[:, None], candidates].double()  # (B, trials, D)
        trial = distances(points)  # (B, trials, N)
        torch.minimum(trial, closest[:, None], out=trial)
        potentials = _potentials(trial)
        best = potentials.argmin(-1)  # the first candidate of the lowest potential
        for item, winner in enumerate(best.tolist()):  # copied from a view: no third (B, N) array
            closest[item].copy_(trial[item, winner])
        potential = potentials[rows, best]
        del trial  # before the next centre's: one (B, trials, N) array at a time (window_memory)
        centres.append(points[rows, best])
    return torch.stack(centres, dim=1)


def _potentials(distances: torch.Tensor, *, first: bool = False) -> torch.Tensor:
    """(B, M, N) float32 -> (B, M) sums, each item by numpy on the CPU with scikit-learn's
    expression: ``closest @ weights`` for the first centre, ``trials @ weights[:, None]`` after."""
    host = distances.detach().cpu().numpy()
    if first:
        weights = np.ones(host.shape[-1], dtype=np.float32)
        sums = np.stack([item @ weights for item in host])
    else:
        column = np.ones((host.shape[-1], 1), dtype=np.float32)
        sums = np.stack([(item @ column)[:, 0] for item in host])
    return torch.from_numpy(sums.astype(np.float64)).to(distances.device)


def kmeans(
    x: torch.Tensor,
    k: int,
    *,
    max_iter: int = 300,
    tol: float = 1e-4,
    seed: int = 0,
    chunk_rows: int = CHUNK_ROWS,
    in_place: bool = False,
    on_iteration: Callable[[], None] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, N, D) -> labels (B, N) int64 and centres (B, k, D) float32, each item on its own.

    Every pass over the points goes ``chunk_rows`` points at a time (bounded memory for the
    millions of rows of a joint map; one chunk when they fit, as for single frames). ``in_place``:
    ``x`` (float32) is centred in place instead of copied. ``on_iteration`` is told of each Lloyd step.
    """
    if x.ndim != 3:
        raise ShapeError("x", "(B, N, D)", tuple(x.shape))
    if not 1 <= k <= x.shape[1]:
        raise ValueError(f"k must be in 1..{x.shape[1]} (the number of points), got {k}")
    batch, n = x.shape[:2]
    parts = _chunks(n, chunk_rows)
    if len(parts) == 1:
        limit = tol * x.double().var(1, unbiased=False).mean(-1)  # (B,)
    else:
        limit = tol * _chunked_variance(x, parts)
    mean = _data_mean(x, parts)
    if in_place and x.dtype == torch.float32:
        data = x.sub_(mean)
    else:
        data = x.float() - mean
    centres = kmeans_plus_plus(data, k, seed, chunk_rows=chunk_rows).float()
    previous = torch.full((batch, n), -1, dtype=torch.long, device=x.device)
    labels = previous
    active = torch.ones(batch, dtype=torch.bool, device=x.device)
    strict = torch.zeros_like(active)
    for _ in range(max_iter):
        assigned = _assign(data, centres, parts)
        updated = _update(data, assigned, centres, k, parts)
        shift = (updated - centres).pow(2).sum((1, 2)).double()
        unchanged = (assigned == previous).all(-1)
        centres = torch.where(active[:, None, None], updated, centres)
        labels = torch.where(active[:, None], assigned, labels)
        strict |= active & unchanged
        active &= ~unchanged & (shift > limit)
        previous = assigned
        if on_iteration is not None:
            on_iteration()
        if not bool(active.any()):
            break
    # a tolerance (or iteration) stop moved the centres after the last assignment: assign again
    labels = torch.where(strict[:, None], labels, _assign(data, centres, parts))
    return labels, centres + mean


def _data_mean(x: torch.Tensor, parts: list[slice]) -> torch.Tensor:
    """(B, 1, D) float32 mean over N, as scikit-learn centres the data (``X.mean(axis=0)``): numpy's
    float32 sum, row after row (chunks carry the running sum, which gives the same sum)."""
    means = []
    for item in x:
        total = np.zeros((1, x.shape[2]), dtype=np.float32)
        for part in parts:
            rows = item[part].detach().float().cpu().numpy()
            total = np.add.reduce(np.concatenate([total, rows]), axis=0, keepdims=True)
        means.append(total / np.float32(x.shape[1]))
    return torch.from_numpy(np.stack(means)).to(x.device)


def _chunked_variance(x: torch.Tensor, parts: list[slice]) -> torch.Tensor:
    """(B,) mean per-feature population variance, in float64, two passes chunk by chunk."""
    mean = _total(x[:, part].double().sum(1, keepdim=True) for part in parts) / x.shape[1]
    squares = _total((x[:, part].double() - mean).pow(2).sum(1) for part in parts)
    return (squares / x.shape[1]).mean(-1)


def _assign(x: torch.Tensor, centres: torch.Tensor, parts: list[slice] = _WHOLE) -> torch.Tensor:
    """Nearest centre of every point: argmin of |c|^2 - 2 x.c (|x|^2 does not change it)."""
    norms = (centres * centres).sum(-1)[:, None, :]
    return torch.cat([(norms - 2.0 * x[:, p] @ centres.transpose(1, 2)).argmin(-1) for p in parts], dim=1)


def _update(
    x: torch.Tensor, labels: torch.Tensor, centres: torch.Tensor, k: int, parts: list[slice] = _WHOLE
) -> torch.Tensor:
    """New centres: the mean of each cluster's points, after moving empty clusters (see module)."""
    sums = torch.zeros(x.shape[0], k, x.shape[2], dtype=x.dtype, device=x.device)
    counts = torch.zeros(x.shape[0], k, dtype=x.dtype, device=x.device)
    for part in parts:
        one_hot = torch.nn.functional.one_hot(labels[:, part], k).to(x.dtype)  # (B, n, k)
        sums += one_hot.transpose(1, 2) @ x[:, part]  # (B, k, D)
        counts += one_hot.sum(1)  # (B, k)
    for b in torch.nonzero((counts == 0).any(-1)).flatten().tolist():  # rare: one item at a time
        _relocate(x[b], labels[b], centres[b], sums[b], counts[b], parts=parts)
    means = sums / counts.clamp_min(1.0)[..., None]
    largest = means[torch.arange(x.shape[0], device=x.device), counts.argmax(-1)]  # (B, D)
    return torch.where(counts[..., None] > 0, means, largest[:, None, :])


def _relocate(
    x: torch.Tensor,
    labels: torch.Tensor,
    centres: torch.Tensor,
    sums: torch.Tensor,
    counts: torch.Tensor,
    *,
    parts: list[slice],
) -> None:
    """In place: each empty cluster takes one of the points farthest from their centres, chosen as
    scikit-learn chooses them: numpy's float32 distances and ``argpartition``, in its order."""
    empty = torch.nonzero(counts == 0).flatten()
    held = centres.detach().cpu().numpy()
    distances = np.concatenate([_numpy_distances(x[p], held, labels[p]) for p in parts])
    if float(distances.max()) == 0.0:
        return  # more clusters than distinct points: nothing to move
    n_empty = empty.numel()
    far = np.argpartition(distances, -n_empty)[: -n_empty - 1 : -1]
    for cluster, point in zip(empty.tolist(), far.tolist(), strict=True):
        owner = int(labels[point])
        sums[owner] -= x[point]
        sums[cluster] = x[point]
        counts[owner] -= 1
        counts[cluster] = 1


def _numpy_distances(x: torch.Tensor, centres: np.ndarray, labels: torch.Tensor) -> np.ndarray:
    """Each point's squared distance to its centre, as scikit-learn computes it (numpy, float32)."""
    points = x.detach().cpu().numpy()
    return ((points - centres[labels.cpu().numpy()]) ** 2).sum(axis=1)


def kmeans_sklearn(
    x: torch.Tensor, k: int, *, max_iter: int = 300, tol: float = 1e-4, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """The same as :func:`kmeans`, by ``sklearn.cluster.KMeans`` itself, one item at a time on CPU."""
    if x.ndim != 3:
        raise ShapeError("x", "(B, N, D)", tuple(x.shape))
    try:
        from sklearn.cluster import KMeans  # noqa: PLC0415  (optional extra)
    except ImportError as err:
        raise PipelineConfigError(
            "alignment.kmeans = 'sklearn' needs scikit-learn: pip install 'otas-logs[sklearn]'"
        ) from err
    labels, centres = [], []
    for item in x.detach().float().cpu().numpy():
        model = KMeans(n_clusters=k, random_state=seed, max_iter=max_iter, tol=tol, n_init=1)
        labels.append(torch.from_numpy(model.fit_predict(item).astype(np.int64)))
        centres.append(torch.from_numpy(model.cluster_centers_.astype(np.float32)))
    return torch.stack(labels).to(x.device), torch.stack(centres).to(x.device)


def cluster(
    x: torch.Tensor,
    config: AlignmentConfig,
    *,
    in_place: bool = False,
    on_iteration: Callable[[], None] | None = None,
) -> torch.Tensor:
    """(B, N, D) rows -> (B, N) int64 labels with the preset's k-means backend and settings.

    ``in_place`` and ``on_iteration`` reach the torch backend (see :func:`kmeans`)."""
    k, iterations, tol, seed = config.clusters, config.kmeans_iterations, config.kmeans_tolerance, config.seed
    if config.kmeans == "sklearn":
        return kmeans_sklearn(x, k, max_iter=iterations, tol=tol, seed=seed)[0]
    run = kmeans(x, k, max_iter=iterations, tol=tol, seed=seed, in_place=in_place, on_iteration=on_iteration)
    return run[0]
