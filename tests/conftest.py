"""Shared fixtures: small sample bags, also converted to other containers with rosbags, written once
per test session into a temporary folder."""

from __future__ import annotations

import functools
from collections.abc import Iterator
from pathlib import Path

import pytest
from rosbags.convert import convert
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_typestore

from otas_logs.cli import main
from otas_logs.sample import SampleOptions, write_sample_bag
from tests._model_cache import shared_random_models  # noqa: F401 - an autouse session fixture
from tests._s3 import S3Store, run_store

SMALL = SampleOptions(frames=12, width=160, height=120, seed=3)


@pytest.fixture(scope="session")
def sample_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 12-frame raw rgb8 sample recording at 160x120."""
    path = tmp_path_factory.mktemp("sample") / "sample.mcap"
    write_sample_bag(path, SMALL)
    return path


@pytest.fixture(scope="session")
def sample_lidar_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same drive with the sample's spinning LiDAR and its per-point ground truth."""
    path = tmp_path_factory.mktemp("sample") / "sample_lidar.mcap"
    write_sample_bag(path, SampleOptions(**{**SMALL.__dict__, "lidar": True}))
    return path


@pytest.fixture(scope="session")
def sample_bag_compressed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same recording with JPEG CompressedImage colour frames."""
    path = tmp_path_factory.mktemp("sample") / "sample_jpeg.mcap"
    write_sample_bag(path, SampleOptions(**{**SMALL.__dict__, "compressed": True}))
    return path


@pytest.fixture(scope="session")
def sample_ros1_bag(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample bag converted as rosbags-convert does (which also adds ROS 1 header seq)."""
    out = tmp_path_factory.mktemp("ros1") / "sample.bag"
    convert([sample_bag], out, "", 0, None, "file", None, None, [], [], [], [])
    return out


@pytest.fixture(scope="session")
def sample_noetic_bag(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample recording as ROS 1 records it (Noetic definitions: CameraInfo D K R P, header seq)."""
    from tests._ros1 import write_noetic_bag

    return write_noetic_bag(sample_bag, tmp_path_factory.mktemp("noetic") / "sample.bag")


@pytest.fixture(scope="session")
def sample_noetic_bag_compressed(
    sample_bag_compressed: Path, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    from tests._ros1 import write_noetic_bag

    return write_noetic_bag(sample_bag_compressed, tmp_path_factory.mktemp("noetic") / "sample_jpeg.bag")


@pytest.fixture(scope="session")
def sample_ros1_mcap(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same as ROS 1 messages in MCAP (profile ros1, ros1msg schemas)."""
    from tests._ros1 import write_ros1_mcap

    return write_ros1_mcap(sample_bag, tmp_path_factory.mktemp("ros1mcap") / "sample_ros1.mcap")


# The sample recording split over three files, as recorders split it (tests/_split.py).


@pytest.fixture(scope="session")
def split_noetic_bags(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """``rosbag record --split``: run_0.bag, run_1.bag, run_2.bag in the Noetic definitions."""
    from tests._split import write_split_noetic_bags

    return write_split_noetic_bags(sample_bag, tmp_path_factory.mktemp("split_ros1"))


@pytest.fixture(scope="session")
def split_mcaps(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """run_0.mcap, run_1.mcap, run_2.mcap, each with its own schemas, channels and metadata."""
    from tests._split import write_split_mcaps

    return write_split_mcaps(sample_bag, tmp_path_factory.mktemp("split_mcap"))


@pytest.fixture(scope="session")
def split_db3_folder(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A rosbag2 folder with three .db3 storage files and one metadata.yaml."""
    from tests._split import write_split_rosbag2

    return write_split_rosbag2(sample_bag, tmp_path_factory.mktemp("split_ros2") / "run", storage="sqlite3")


@pytest.fixture(scope="session")
def split_mcap_folder(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A rosbag2 folder with three .mcap storage files and one metadata.yaml."""
    from tests._split import write_split_rosbag2

    return write_split_rosbag2(sample_bag, tmp_path_factory.mktemp("split_ros2") / "run", storage="mcap")


def _ros2_bag(sample_bag: Path, out: Path, storage: StoragePlugin) -> Path:
    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([sample_bag]) as reader, Rosbag2Writer(out, version=8, storage_plugin=storage) as writer:
        connections = {
            c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections
        }
        for connection, timestamp, raw in reader.messages():
            writer.write(connections[connection.id], timestamp, raw)
    return out


@pytest.fixture(scope="session")
def sample_db3_folder(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _ros2_bag(sample_bag, tmp_path_factory.mktemp("ros2") / "sample_db3", StoragePlugin.SQLITE3)


@pytest.fixture(scope="session")
def sample_mcap_folder(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _ros2_bag(sample_bag, tmp_path_factory.mktemp("ros2") / "sample_mcap", StoragePlugin.MCAP)


# Real model architectures with seeded random weights, built once per session, on CPU.


@pytest.fixture(scope="session")
def cpu():
    import torch

    from otas_logs.models.runtime import Runtime

    return Runtime(torch.device("cpu"), "fp32")


@pytest.fixture(scope="session")
def random_weights():
    from otas_logs.models.weights import WeightsSource

    return WeightsSource(kind="random", seed=0)


@pytest.fixture(scope="session")
def random_encoders(cpu, random_weights):
    """DINOv2 ViT-S/14 reg4 + CLIP ViT-B/16, no refiner."""
    from otas_logs.config import load_preset
    from otas_logs.models.build import build_encoders

    return build_encoders(load_preset("small", refine=False), random_weights, cpu, warn=False)


@pytest.fixture(scope="session")
def sam_tiny(cpu, random_weights):
    from otas_logs.models.catalog import CATALOG
    from otas_logs.models.sam2_refiner import build_sam2_refiner

    return build_sam2_refiner(CATALOG["sam2.1_hiera_t"], random_weights, cpu)


@pytest.fixture(scope="session")
def sam_large(cpu, random_weights):
    from otas_logs.models.catalog import CATALOG
    from otas_logs.models.sam2_refiner import build_sam2_refiner

    return build_sam2_refiner(CATALOG["sam2.1_hiera_l"], random_weights, cpu)


@pytest.fixture(scope="module")
def cached_text_encoder():
    """The CLI's text encoder built once for the module: each case reads a file, not a model."""
    from otas_logs.models import build

    built = functools.lru_cache(maxsize=4)(build.build_text_encoder)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(build, "build_text_encoder", built)
        yield


@pytest.fixture(scope="module")
def stored(tmp_path_factory, cached_text_encoder):
    """(annotated log, map) of a tiny 4-frame sample, random weights."""
    folder = tmp_path_factory.mktemp("stored")
    log, annotated, mapped = folder / "log.mcap", folder / "log.otas.mcap", folder / "log.map.mcap"
    write_sample_bag(log, SampleOptions(frames=4, width=64, height=48, seed=3))
    tiny = ["--weights", "random", "--device", "cpu", "--no-refine", "--set", "alignment.grid_size=8"]
    assert main(["annotate", str(log), "-o", str(annotated), *tiny, "--prompt", "road"]) == 0
    assert main(["map", str(log), "-o", str(mapped), *tiny, "--prompt", "tree"]) == 0
    return annotated, mapped


@pytest.fixture(scope="session")
def local_ray():
    """One local Ray instance for the session's Ray tests: started once (4-6 s on 2 cores), its
    worker processes keep the models they built (label's per-process cache) from test to test.
    ``ray_tasks(None)`` uses a running instance and leaves it running."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="session")
def s3_store(tmp_path_factory: pytest.TempPathFactory) -> Iterator[S3Store]:
    """A real S3-compatible server (moto) on 127.0.0.1, the AWS variables pointing at it."""
    yield from run_store(tmp_path_factory.mktemp("moto") / "server.log")
