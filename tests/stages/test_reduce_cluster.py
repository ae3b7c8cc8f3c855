"""PCA and k-means against numpy references on separable synthetic data; determinism; empty clusters."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from otas_logs.stages.alignment import pool_by_label
from otas_logs.stages.kmeans import kmeans, kmeans_plus_plus
from otas_logs.stages.reduce import pca_reduce


def _blobs(seed, n_per=40, centres=4, dim=16, spread=0.05):
    rng = np.random.default_rng(seed)
    means = rng.normal(size=(centres, dim)) * 2.0
    truth = np.repeat(np.arange(centres), n_per)
    points = means[truth] + rng.normal(scale=spread, size=(truth.size, dim))
    order = rng.permutation(truth.size)
    return points[order].astype(np.float32), truth[order]


def _numpy_pca(x, r):
    centred = x - x.mean(0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return centred @ vt[:r].T


def test_pca_matches_numpy_svd_up_to_the_sign_of_each_axis():
    rng = np.random.default_rng(0)
    scales = np.array([6.0, 5.0, 4.0, 3.0, 2.0] + [0.3] * 19)  # well separated leading variances
    rotation, _ = np.linalg.qr(rng.normal(size=(24, 24)))
    x = ((rng.normal(size=(300, 24)) * scales) @ rotation + 3.0).astype(np.float32)
    ours = pca_reduce(torch.from_numpy(x)[None], 5, normalize=False)[0].numpy()
    reference = _numpy_pca(x.astype(np.float64), 5)
    signs = np.sign((ours * reference).sum(0))
    np.testing.assert_allclose(ours, reference * signs, atol=2e-4)


def test_pca_is_batched_sign_fixed_and_normalised():
    a, _ = _blobs(1)
    b, _ = _blobs(2)
    batch = pca_reduce(torch.from_numpy(np.stack([a, b])), 3)
    single = pca_reduce(torch.from_numpy(b)[None], 3)
    assert torch.allclose(batch[1], single[0], atol=1e-5)
    assert torch.allclose(batch.norm(dim=-1), torch.ones(2, a.shape[0]), atol=1e-5)
    flipped = pca_reduce(-torch.from_numpy(a)[None], 3)  # same data, mirrored: same axes up to sign fixing
    assert torch.allclose(flipped.abs(), batch[0:1].abs(), atol=1e-4)


def _numpy_lloyd(x, centres, iterations=100):
    for _ in range(iterations):
        labels = ((x[:, None] - centres[None]) ** 2).sum(-1).argmin(1)
        updated = np.stack(
            [x[labels == j].mean(0) if (labels == j).any() else centres[j] for j in range(len(centres))]
        )
        if np.allclose(updated, centres):
            break
        centres = updated
    return ((x[:, None] - centres[None]) ** 2).sum(-1).argmin(1), centres


def _same_partition(a, b):
    pairs = set(zip(a.tolist(), b.tolist(), strict=True))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def test_kmeans_agrees_with_a_numpy_lloyd_reference_and_recovers_the_blobs():
    x, truth = _blobs(3)
    xt = torch.from_numpy(x)[None]
    labels, centres = kmeans(xt, 4, iterations=100, seed=5)
    init = kmeans_plus_plus(xt, 4, 5)[0].numpy()
    ref_labels, ref_centres = _numpy_lloyd(x.astype(np.float64), init.astype(np.float64))
    np.testing.assert_array_equal(labels[0].numpy(), ref_labels)
    np.testing.assert_allclose(centres[0].numpy(), ref_centres, atol=1e-4)
    assert _same_partition(labels[0].numpy(), truth)


def test_kmeans_is_deterministic_for_a_seed_and_batched():
    x = torch.from_numpy(np.stack([_blobs(4, spread=0.8)[0], _blobs(5, spread=0.8)[0]]))
    a, _ = kmeans(x, 6, seed=1)
    b, _ = kmeans(x, 6, seed=1)
    assert torch.equal(a, b)
    assert a.shape == (2, 160) and int(a.max()) < 6
    alone, _ = kmeans(x[1:], 6, seed=1)
    assert torch.equal(alone[0], a[1])  # a frame's clusters do not depend on its batch


def test_kmeans_with_fewer_distinct_points_than_clusters_leaves_clusters_empty():
    x = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]).repeat(10, 1)[None]  # 3 distinct points, k = 5
    labels, centres = kmeans(x, 5, seed=0)
    assert torch.isfinite(centres).all()
    assert len(set(labels[0].tolist())) == 3
    # identical points always share a label
    assert torch.equal(labels[0, :3].repeat(10), labels[0])
    values = torch.randn(1, 30, 8)
    pooled, present = pool_by_label(values, labels, 5)
    assert int(present.sum()) == 3
    assert torch.equal(pooled[~present], torch.zeros(2, 8))  # empty clusters pool to zero rows
    assert torch.allclose(pooled[present].norm(dim=-1), torch.ones(3), atol=1e-5)


def test_kmeans_refuses_more_clusters_than_points():
    with pytest.raises(ValueError, match="k must be"):
        kmeans(torch.zeros(1, 3, 2), 4)


def test_pool_by_label_averages_raw_vectors_then_normalises():
    values = torch.tensor([[[2.0, 0.0], [0.0, 2.0], [0.0, 3.0]]])
    labels = torch.tensor([[0, 0, 1]])
    pooled, present = pool_by_label(values, labels, 2)
    assert torch.allclose(pooled[0, 0], torch.tensor([2**-0.5, 2**-0.5]))
    assert torch.allclose(pooled[0, 1], torch.tensor([0.0, 1.0]))
    assert present.all()
