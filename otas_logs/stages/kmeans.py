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

The potentials are computed in float64 and the Lloyd steps in float32 (scikit-learn's precisions
for float32 data), so labels agree with scikit-learn's except where distances tie within rounding.
``kmeans_sklearn`` calls scikit-learn itself (the optional ``sklearn`` extra).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch

from otas_logs.config.preset import AlignmentConfig
from otas_logs.errors import PipelineConfigError, ShapeError

__all__ = ["cluster", "kmeans", "kmeans_plus_plus", "kmeans_sklearn", "local_trials"]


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


def _squared_distances(x: torch.Tensor, x_sq: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """(B, N, D) with its (B, N) squared norms, (B, M, D) points -> (B, M, N) squared distances."""
    d2 = (points * points).sum(-1)[..., None] - 2.0 * points @ x.transpose(1, 2) + x_sq[:, None, :]
    return d2.clamp_min_(0.0)


def kmeans_plus_plus(x: torch.Tensor, k: int, seed: int = 0) -> torch.Tensor:
    """Greedy k-means++ centres (B, k, D) of (B, N, D) points, in float64, as scikit-learn picks them."""
    batch, n, _ = x.shape
    rows = torch.arange(batch, device=x.device)
    first, uniforms = _draws(seed, k, n)
    x64 = x.double()
    x_sq = (x64 * x64).sum(-1)
    centres = [x64[:, first]]
    closest = _squared_distances(x64, x_sq, centres[0][:, None])[:, 0]  # (B, N)
    potential = closest.sum(-1)  # (B,)
    draws = torch.from_numpy(uniforms).to(x.device)
    for j in range(1, k):
        targets = draws[j - 1][None, :] * potential[:, None]  # (B, trials)
        candidates = torch.searchsorted(closest.cumsum(-1), targets).clamp_max_(n - 1)
        points = x64[rows[:, None], candidates]  # (B, trials, D)
        trial = torch.minimum(closest[:, None], _squared_distances(x64, x_sq, points))  # (B, trials, N)
        best = trial.sum(-1).argmin(-1)  # the first candidate of the lowest potential
        closest = trial[rows, best]
        potential = closest.sum(-1)
        centres.append(points[rows, best])
    return torch.stack(centres, dim=1)


def kmeans(
    x: torch.Tensor, k: int, *, max_iter: int = 300, tol: float = 1e-4, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, N, D) -> labels (B, N) int64 and centres (B, k, D) float32, each item on its own."""
    if x.ndim != 3:
        raise ShapeError("x", "(B, N, D)", tuple(x.shape))
    if not 1 <= k <= x.shape[1]:
        raise ValueError(f"k must be in 1..{x.shape[1]} (the number of points), got {k}")
    mean = x.float().mean(1, keepdim=True)
    data = x.float() - mean
    limit = tol * x.double().var(1, unbiased=False).mean(-1)  # (B,)
    centres = kmeans_plus_plus(data, k, seed).float()
    batch, n = data.shape[:2]
    previous = torch.full((batch, n), -1, dtype=torch.long, device=x.device)
    labels = previous
    active = torch.ones(batch, dtype=torch.bool, device=x.device)
    strict = torch.zeros_like(active)
    for _ in range(max_iter):
        assigned = _assign(data, centres)
        updated = _update(data, assigned, centres, k)
        shift = (updated - centres).pow(2).sum((1, 2)).double()
        unchanged = (assigned == previous).all(-1)
        centres = torch.where(active[:, None, None], updated, centres)
        labels = torch.where(active[:, None], assigned, labels)
        strict |= active & unchanged
        active &= ~unchanged & (shift > limit)
        previous = assigned
        if not bool(active.any()):
            break
    # a tolerance (or iteration) stop moved the centres after the last assignment: assign again
    labels = torch.where(strict[:, None], labels, _assign(data, centres))
    return labels, centres + mean


def _assign(x: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """Nearest centre of every point: argmin of |c|^2 - 2 x.c (|x|^2 does not change it)."""
    scores = (centres * centres).sum(-1)[:, None, :] - 2.0 * x @ centres.transpose(1, 2)
    return scores.argmin(-1)


def _update(x: torch.Tensor, labels: torch.Tensor, centres: torch.Tensor, k: int) -> torch.Tensor:
    """New centres: the mean of each cluster's points, after moving empty clusters (see module)."""
    one_hot = torch.nn.functional.one_hot(labels, k).to(x.dtype)  # (B, N, k)
    sums = one_hot.transpose(1, 2) @ x  # (B, k, D)
    counts = one_hot.sum(1)  # (B, k)
    for b in torch.nonzero((counts == 0).any(-1)).flatten().tolist():  # rare: one item at a time
        _relocate(x[b], labels[b], centres[b], sums[b], counts[b])
    means = sums / counts.clamp_min(1.0)[..., None]
    largest = means[torch.arange(x.shape[0], device=x.device), counts.argmax(-1)]  # (B, D)
    return torch.where(counts[..., None] > 0, means, largest[:, None, :])


def _relocate(
    x: torch.Tensor, labels: torch.Tensor, centres: torch.Tensor, sums: torch.Tensor, counts: torch.Tensor
) -> None:
    """In place: each empty cluster takes one of the points farthest from their centres."""
    empty = torch.nonzero(counts == 0).flatten()
    distances = (x - centres[labels]).pow(2).sum(-1)
    if float(distances.max()) == 0.0:
        return  # more clusters than distinct points: nothing to move
    far = torch.argsort(distances, descending=True, stable=True)[: empty.numel()]
    for cluster, point in zip(empty.tolist(), far.tolist(), strict=True):
        owner = int(labels[point])
        sums[owner] -= x[point]
        sums[cluster] = x[point]
        counts[owner] -= 1
        counts[cluster] = 1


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


def cluster(x: torch.Tensor, config: AlignmentConfig) -> torch.Tensor:
    """(B, N, D) rows -> (B, N) int64 labels with the preset's k-means backend and settings."""
    run = kmeans_sklearn if config.kmeans == "sklearn" else kmeans
    labels, _ = run(
        x, config.clusters, max_iter=config.kmeans_iterations, tol=config.kmeans_tolerance, seed=config.seed
    )
    return labels
