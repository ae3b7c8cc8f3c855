"""`otas-logs tune` over an annotated log in object storage: the same frames as from disk."""

from __future__ import annotations

import numpy as np

from otas_logs.storage.urls import ObjectUrl
from otas_logs.tune.session import load_sample


def test_a_sample_loaded_from_the_store_is_the_one_loaded_from_disk(s3_store, oracle_annotated):
    path, _, text = oracle_annotated
    url = ObjectUrl(s3_store.put(path, f"s3://{s3_store.bucket()}/runs/oracle.otas.mcap"))
    remote, local = load_sample(url, text, frames=4), load_sample(path, text, frames=4)
    assert len(remote) == len(local) == 4
    for a, b in zip(remote, local, strict=True):
        assert (a.stamp_ns, a.camera, a.image_size) == (b.stamp_ns, b.camera, b.image_size)
        assert a.rgb is not None and np.array_equal(a.rgb, b.rgb)  # the same stored bytes, decoded
        assert np.array_equal(a.alignment.labels, b.alignment.labels)
        assert np.array_equal(a.alignment.pooled, b.alignment.pooled)  # stored float32 bytes, read back
