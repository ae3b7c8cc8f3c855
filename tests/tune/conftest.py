"""An annotated sample log made with the oracle encoders, and a tune session over it."""

from __future__ import annotations

import pytest
import torch

from otas_logs.config import load_preset
from otas_logs.formats.provenance import read_provenance
from otas_logs.jobs.annotate import AnnotateRequest, annotate
from otas_logs.jobs.setup import resolve_models
from otas_logs.tune.session import TuneSession, load_sample
from tests._bagdata import read_bag
from tests.stages._oracle import CLASS_NAMES, oracle_encoders


class LenientOracleText:
    """The oracle text encoder, with an all-zero vector for words that name no sample class: the
    page sends whatever is typed."""

    def __init__(self, oracle) -> None:
        self.model_id, self.embed_dim, self._vectors = oracle.model_id, oracle.embed_dim, oracle.vectors
        self.calls: list[list[str]] = []

    def encode_text(self, prompts):
        self.calls.append(list(prompts))
        zero = torch.zeros(self.embed_dim)
        rows = [self._vectors[CLASS_NAMES.index(p)] if p in CLASS_NAMES else zero for p in prompts]
        return torch.stack(rows) if rows else torch.zeros(0, self.embed_dim)


@pytest.fixture(scope="package")
def oracle_annotated(sample_bag, tmp_path_factory, cpu):
    """(annotated MCAP, decoded sample bag, lenient oracle text encoder)."""
    bag = read_bag(sample_bag)
    encoders = oracle_encoders(bag, cpu)
    out = tmp_path_factory.mktemp("tune") / "oracle.otas.mcap"
    annotate(AnnotateRequest(sample_bag, out), load_preset("small", refine=False), encoders, None)
    return out, bag, LenientOracleText(encoders.text)


@pytest.fixture
def session(oracle_annotated):
    path, _, text = oracle_annotated
    # the preset the log was annotated with, as the CLI resolves it (no model is built)
    setup = resolve_models(None, weights="random", made_with=read_provenance(path))
    return TuneSession(load_sample(path, text), setup.preset, text, source=path)
