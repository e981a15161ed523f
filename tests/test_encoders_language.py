"""The frozen language encoder: all-MiniLM-L6-v2 from its PyPI package, offline, with an embedding cache."""

from __future__ import annotations

import pytest
import torch
from ssm_vla.encoders import EncoderError, build_language_encoder


@pytest.fixture(scope="module")
def minilm():
    return build_language_encoder("minilm_l6")


def test_embeddings_are_384_d_and_unit_norm(minilm):
    out = minilm.encode(["pick up the red block", "open the drawer"])
    assert out.shape == (2, 384) and out.dtype == torch.float32
    assert torch.allclose(out.norm(dim=-1), torch.ones(2), atol=1e-5)


def test_paraphrases_are_closer_than_unrelated_instructions(minilm):
    a, b, c = minilm.encode(["pick up the red block", "grasp the red cube", "turn off the light"])
    assert float(a @ b) > float(a @ c) + 0.1


def test_a_cache_hit_reuses_the_embedding_without_recomputing(minilm, monkeypatch):
    first = minilm.encode("push the blue button to the left")
    cached = minilm.cached("push the blue button to the left")

    def fail(texts):
        raise AssertionError(f"recomputed {texts}")

    monkeypatch.setattr(minilm, "_compute", fail)
    again = minilm.encode("push the blue button to the left")
    assert torch.equal(first, again) and torch.equal(cached, again[0])
    assert minilm.cached("push the blue button to the left") is cached


def test_batch_of_cached_and_new_texts_computes_only_the_new_ones(minilm, monkeypatch):
    minilm.encode("lift the pink block")
    seen = []
    compute = minilm._compute
    monkeypatch.setattr(minilm, "_compute", lambda texts: seen.extend(texts) or compute(texts))
    out = minilm.encode(["lift the pink block", "rotate the red block right", "lift the pink block"])
    assert seen == ["rotate the red block right"]
    assert torch.equal(out[0], out[2])


def test_cache_is_bounded_and_evicts_the_least_recently_used():
    enc = build_language_encoder("minilm_l6", cache_size=2)
    enc.encode(["one", "two"])
    enc.encode("one")  # "two" is now the least recently used
    enc.encode("three")
    assert enc.cached("two") is None and enc.cached("one") is not None and enc.cached("three") is not None


def test_empty_instruction_and_non_strings_are_errors(minilm):
    with pytest.raises(EncoderError, match="empty instruction"):
        minilm.encode(["open the drawer", "  "])
    with pytest.raises(EncoderError, match="sequence of strings"):
        minilm.encode([3])


def test_unknown_language_encoder_is_an_error():
    with pytest.raises(EncoderError, match="unknown language encoder 'clip'.*minilm_l6"):
        build_language_encoder("clip")


def test_language_encoder_is_frozen(minilm):
    assert not minilm.model.training and not any(p.requires_grad for p in minilm.parameters())
