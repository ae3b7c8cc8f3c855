"""PCA against numpy; k-means against known optima and scikit-learn; determinism; empty clusters."""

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


def _same_partition(a, b):
    pairs = set(zip(a.tolist(), b.tolist(), strict=True))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def test_kmeans_finds_the_known_optimum_with_scikit_learns_draws():
    """Four points on a line, k = 2: the optimum is {0, 1}, {10, 11} with centres 0.5 and 10.5.
    RandomState(0)'s first uniform is 0.5488..., so the first centre is point floor(0.5488 * 4) = 2
    and its cluster gets label 0, as in scikit-learn."""
    assert np.random.RandomState(0).random_sample() == pytest.approx(0.5488135039273248)
    x = torch.tensor([[[0.0], [1.0], [10.0], [11.0]]])
    labels, centres = kmeans(x, 2)
    assert labels.tolist() == [[1, 1, 0, 0]]
    assert centres[0, :, 0].tolist() == pytest.approx([10.5, 0.5])


def test_kmeans_recovers_blobs_and_their_means():
    x, truth = _blobs(3)
    labels, centres = kmeans(torch.from_numpy(x)[None], 4)
    assert _same_partition(labels[0].numpy(), truth)
    means = np.stack([x[labels[0].numpy() == j].mean(0) for j in range(4)])
    np.testing.assert_allclose(centres[0].numpy(), means, atol=1e-5)


def test_kmeans_plus_plus_is_greedy_over_scikit_learns_trials():
    from otas_logs.stages.kmeans import local_trials

    assert [local_trials(k) for k in (2, 4, 12, 24, 30)] == [2, 3, 4, 5, 5]  # 2 + int(ln k)
    x, _ = _blobs(6, centres=5)
    init = kmeans_plus_plus(torch.from_numpy(x)[None], 5, seed=0)[0].numpy()
    # every centre is a data point, one per blob (D^2 sampling with greedy trials spreads them)
    rows = [int(np.argmin(((x - c) ** 2).sum(1))) for c in init]
    np.testing.assert_allclose(x[rows], init, atol=1e-6)
    assert len({int(r) for r in _blobs(6, centres=5)[1][rows]}) == 5


def _reduced_tokens(seed, n, dim):
    """Rows like stage 3's output: PCA-reduced, L2-normalised random tokens."""
    tokens = torch.from_numpy(np.random.default_rng(seed).normal(size=(1, n, 64)).astype(np.float32))
    return pca_reduce(tokens, dim)[0].numpy()


@pytest.mark.parametrize(
    ("seed", "n", "dim", "k"), [(0, 256, 12, 24), (1, 1024, 4, 4), (2, 256, 4, 4), (3, 1024, 12, 24)]
)
def test_kmeans_labels_equal_scikit_learns(seed, n, dim, k):
    """The reference's KMeans(n_clusters=k, random_state=0), label for label."""
    sklearn = pytest.importorskip("sklearn.cluster")
    x = _reduced_tokens(seed, n, dim)
    expected = sklearn.KMeans(n_clusters=k, random_state=0, n_init=1).fit(x)
    labels, centres = kmeans(torch.from_numpy(x)[None], k)
    np.testing.assert_array_equal(labels[0].numpy(), expected.labels_)
    np.testing.assert_allclose(centres[0].numpy(), expected.cluster_centers_, atol=1e-5)


def test_the_sklearn_backend_calls_scikit_learn_itself():
    pytest.importorskip("sklearn")
    from otas_logs.config.preset import AlignmentConfig
    from otas_logs.stages.kmeans import cluster

    x = torch.from_numpy(np.stack([_reduced_tokens(4, 256, 12), _reduced_tokens(5, 256, 12)]))
    config = AlignmentConfig(grid_size=16, clusters=24, pca_components=12, kmeans="sklearn")
    by_sklearn = cluster(x, config)
    assert by_sklearn.shape == (2, 256) and by_sklearn.dtype == torch.int64
    assert torch.equal(by_sklearn, cluster(x, AlignmentConfig(grid_size=16, clusters=24, pca_components=12)))


def test_a_missing_scikit_learn_is_explained(monkeypatch):
    import builtins

    from otas_logs.errors import PipelineConfigError
    from otas_logs.stages.kmeans import kmeans_sklearn

    real = builtins.__import__

    def no_sklearn(name, *args, **kwargs):
        if name.startswith("sklearn"):
            raise ImportError("no sklearn")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_sklearn)
    with pytest.raises(PipelineConfigError, match=r"pip install 'otas-logs\[sklearn\]'"):
        kmeans_sklearn(torch.zeros(1, 4, 2), 2)


def test_an_empty_cluster_takes_the_point_farthest_from_its_centre():
    """scikit-learn's relocation: cluster 1 is empty, point 10 is the farthest from its centre (3.25):
    it becomes cluster 1's centre and leaves cluster 0, whose centre is then mean(0, 1, 2) = 1."""
    from otas_logs.stages.kmeans import _update

    x = torch.tensor([[[0.0], [1.0], [2.0], [10.0]]])
    labels = torch.zeros(1, 4, dtype=torch.long)
    centres = torch.tensor([[[3.25], [100.0]]])
    assert _update(x, labels, centres, 2)[0, :, 0].tolist() == [1.0, 10.0]


def test_kmeans_is_deterministic_for_a_seed_and_batched():
    x = torch.from_numpy(np.stack([_blobs(4, spread=0.8)[0], _blobs(5, spread=0.8)[0]]))
    a, _ = kmeans(x, 6, seed=1)
    b, _ = kmeans(x, 6, seed=1)
    assert torch.equal(a, b)
    assert a.shape == (2, 160) and int(a.max()) < 6
    alone, _ = kmeans(x[1:], 6, seed=1)
    assert torch.equal(alone[0], a[1])  # a frame's clusters do not depend on its batch
    assert not torch.equal(kmeans(x, 6, seed=2)[0], a)


def test_kmeans_with_fewer_distinct_points_than_clusters():
    """Nothing to relocate (every point sits on its centre): the spare clusters stay empty."""
    x = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]).repeat(10, 1)[None]  # 3 distinct points, k = 5
    labels, centres = kmeans(x, 5, seed=0)
    assert torch.isfinite(centres).all()
    assert len(set(labels[0].tolist())) == 3
    assert torch.equal(labels[0, :3].repeat(10), labels[0])  # identical points share a label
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


@pytest.mark.parametrize("chunk_rows", [100, 333])
def test_chunked_kmeans_gives_the_labels_of_one_pass(chunk_rows):
    """Every pass over the points in chunks (a joint map's millions of rows): the same seeding and
    labels as one pass over all of them, centres to float32 rounding; in place too."""
    x = torch.from_numpy(np.stack([_reduced_tokens(6, 1024, 12), _reduced_tokens(7, 1024, 12)]))
    labels, centres = kmeans(x.clone(), 24)
    seeded = kmeans_plus_plus(x.clone(), 24)
    assert torch.allclose(kmeans_plus_plus(x.clone(), 24, chunk_rows=chunk_rows), seeded, atol=1e-12)
    iterations = []
    owned = x.clone()
    chunked, chunked_centres = kmeans(
        owned, 24, chunk_rows=chunk_rows, in_place=True, on_iteration=lambda: iterations.append(1)
    )
    assert torch.equal(chunked, labels)
    assert torch.allclose(chunked_centres, centres, atol=1e-5)
    assert 1 <= len(iterations) <= 300
    assert not torch.equal(owned, x)  # centred in place, as asked


def test_an_empty_cluster_is_relocated_across_chunks():
    """The farthest point is found over every chunk: here it sits in the last one."""
    from otas_logs.stages.kmeans import _chunks, _update

    x = torch.tensor([[[0.0], [1.0], [2.0], [10.0]]])
    labels = torch.zeros(1, 4, dtype=torch.long)
    centres = torch.tensor([[[3.25], [100.0]]])
    assert _update(x, labels, centres, 2, _chunks(4, 3))[0, :, 0].tolist() == [1.0, 10.0]


def _spatial_rows(n, dim=12, seed=7):
    """Rows like a joint map's: 40 overlapping clumps on the unit sphere. Uniform draws only (sums
    of three make each clump round), so the data are the same on every CPU."""
    rng = np.random.RandomState(seed)
    means = rng.random_sample((40, dim)) * 2 - 1
    which = rng.randint(0, 40, n)
    noise = sum(rng.random_sample((n, dim)) for _ in range(3)) - 1.5
    x = means[which] + 0.6 * noise
    return (x / np.sqrt((x * x).sum(1, keepdims=True))).astype(np.float32)


def _reference_sklearn():
    sklearn = pytest.importorskip("sklearn")
    if not sklearn.__version__.startswith("1.5."):
        pytest.skip(
            f"the reference pins scikit-learn 1.5.2 (its seeding changed later); {sklearn.__version__} here"
        )
    from sklearn.cluster import KMeans

    return KMeans


@pytest.mark.slow
@pytest.mark.parametrize("n", [100_000, 1_000_000])
def test_kmeans_labels_equal_scikit_learns_at_the_size_of_a_joint_map(n):
    """Spatial clusters 10^5-10^6 rows at once. There a float64 potential would already pick other
    k-means++ centres than scikit-learn's float32 BLAS sums do, and a torch mean would centre the
    data differently; both are computed as scikit-learn computes them. 10^6 rows go in 8 chunks.
    Measured on the development machine: every label equal at both sizes. The bound leaves room
    for distances that tie within float32 rounding in the Lloyd steps, which BLAS kernels order
    differently (on another CPU, scikit-learn's own labels could move there too)."""
    kmeans_class = _reference_sklearn()
    x = _spatial_rows(n)
    expected = kmeans_class(n_clusters=24, random_state=0, n_init=1).fit(x)
    seeded = kmeans_plus_plus(torch.from_numpy(x - x.mean(axis=0))[None], 24)
    labels, _ = kmeans(torch.from_numpy(x)[None], 24)
    differ = int((labels[0].numpy() != expected.labels_).sum())
    assert differ <= n // 10_000, f"{differ} of {n} labels differ from scikit-learn's"
    assert seeded.shape == (1, 24, 12)


def test_empty_clusters_are_relocated_in_scikit_learns_order():
    """Three empty clusters at once, among points at tied distances (+3 and -3 from the centre):
    scikit-learn gives them the points numpy's argpartition returns, in its order (on this CPU:
    other points than a stable sort would take); the same points go to the same clusters here."""
    _reference_sklearn()
    from sklearn.cluster._k_means_common import _relocate_empty_clusters_dense

    from otas_logs.stages.kmeans import _update

    points = np.array([[(i % 4) * (1.0 if i % 8 < 4 else -1.0)] for i in range(20)], dtype=np.float32)
    labels = np.zeros(len(points), dtype=np.int32)
    old = np.array([[0.0], [50.0], [60.0], [70.0]], dtype=np.float32)
    sums = np.zeros_like(old)
    sums[0] = points.sum(0)
    weights = np.array([len(points), 0, 0, 0], dtype=np.float32)
    _relocate_empty_clusters_dense(points, np.ones(len(points), np.float32), old, sums, weights, labels)
    expected = sums / weights[:, None]
    x = torch.from_numpy(points)[None]
    ours = _update(x, torch.from_numpy(labels).long()[None], torch.from_numpy(old)[None], 4)
    np.testing.assert_allclose(ours[0].numpy(), expected, rtol=1e-6)


def test_the_svd_solver_projects_onto_the_covariance_solvers_axes():
    """alignment.pca_solver: the reference's SVD of the centred rows and the covariance's
    eigenvectors give the same signed axes where the variances are apart (here by 28% and more),
    so the same labels; a spatial preset refuses "svd" (its covariance is summed in passes)."""
    from otas_logs.config.preset import load_preset
    from otas_logs.errors import PipelineConfigError

    rng = np.random.default_rng(3)
    scales = np.geomspace(4.0, 0.05, 32)  # neighbouring variances 30% apart
    rows = rng.normal(size=(2, 512, 32)) * scales
    clump = np.arange(512) % 5  # five clumps, each far out along its own axis: no point near a tie,
    rows[:, np.arange(512), clump] += 60.0 - 10.0 * clump  # so the labels do not hang on rounding
    x = torch.from_numpy(rows.astype(np.float32))
    by_covariance = pca_reduce(x, 6)
    by_svd = pca_reduce(x, 6, solver="svd")
    assert torch.allclose(by_svd, by_covariance, atol=1e-4)
    assert torch.equal(kmeans(by_svd, 5)[0], kmeans(by_covariance, 5)[0])
    assert load_preset("small", ['alignment.pca_solver="svd"']).alignment.pca_solver == "svd"
    with pytest.raises(
        PipelineConfigError, match=r"alignment.pca_solver must be 'covariance' with \[spatial\]"
    ):
        load_preset("spatial", ['alignment.pca_solver="svd"'])
