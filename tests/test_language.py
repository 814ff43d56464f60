"""Frozen MiniLM instruction embeddings (offline)."""
from __future__ import annotations

import numpy as np

from ectlab.language.embeddings import EMBED_DIM, embed_texts, load_embeddings, model_path, save_embeddings


def test_model_is_bundled():
    assert (model_path() / "model.safetensors").exists()


def test_embeddings_shape_norm_and_semantics():
    texts = ["pick up the black bowl and place it on the plate",
             "grab the black bowl and put it on the plate",
             "pick up the ketchup bottle and place it on the plate"]
    e = embed_texts(texts)
    assert e.shape == (3, EMBED_DIM) and e.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)
    sim = e @ e.T
    assert sim[0, 1] > sim[0, 2], sim       # a paraphrase is closer than a changed object
    np.testing.assert_allclose(embed_texts(texts[:1])[0], e[0], atol=1e-5)   # batch-independent
    assert embed_texts([]).shape == (0, EMBED_DIM)


def test_save_load_roundtrip(tmp_path):
    texts = ["open the top drawer", "put the bowl on the stove / left side", "café — ünïcode  ", "open the top drawer"]
    mapping = save_embeddings(tmp_path / "emb.npz", texts)
    loaded = load_embeddings(tmp_path / "emb.npz")
    assert set(loaded) == set(texts) == set(mapping)
    for t in texts:
        assert np.array_equal(loaded[t], mapping[t]) and loaded[t].dtype == np.float32
    np.testing.assert_allclose(loaded["open the top drawer"], embed_texts(["open the top drawer"])[0], atol=1e-5)
