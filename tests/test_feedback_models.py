"""The CLIP embedder on a tiny random CLIP the test builds, and the approximate index."""

import json

import numpy as np
import pytest

from modularhil.feedback import FeedbackStore


def _byte_chars():
    bs = (
        list(range(ord("!"), ord("~") + 1))
        + list(range(ord("¡"), ord("¬") + 1))
        + list(range(ord("®"), ord("ÿ") + 1))
    )
    cs, n = bs[:], 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    return [chr(c) for c in cs]


@pytest.fixture(scope="module")
def tiny_clip(tmp_path_factory):
    import torch
    import transformers as tf

    d = tmp_path_factory.mktemp("tiny-clip")
    chars = _byte_chars()
    vocab = {c: i for i, c in enumerate(chars)}
    vocab.update({c + "</w>": len(chars) + i for i, c in enumerate(chars)})
    vocab["<|startoftext|>"] = len(vocab)
    vocab["<|endoftext|>"] = len(vocab)
    (d / "vocab.json").write_text(json.dumps(vocab))
    (d / "merges.txt").write_text("#version: 0.2\n")
    tok = tf.CLIPTokenizer(str(d / "vocab.json"), str(d / "merges.txt"))
    eos = vocab["<|endoftext|>"]
    cfg = tf.CLIPConfig(
        text_config={
            "vocab_size": len(vocab),
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "max_position_embeddings": 77,
            "bos_token_id": vocab["<|startoftext|>"],
            "eos_token_id": eos,
            "pad_token_id": eos,
        },
        vision_config={
            "image_size": 32,
            "patch_size": 8,
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
        },
        projection_dim=16,
    )
    torch.manual_seed(0)
    tf.CLIPModel(cfg).save_pretrained(d)
    tok.save_pretrained(d)
    tf.CLIPImageProcessor(
        size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32}
    ).save_pretrained(d)
    return d


def test_clip_embedder_loads_and_embeds(tiny_clip, tmp_path):
    from modularhil.feedback.clip import ClipEmbedder

    emb = ClipEmbedder(tiny_clip)
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, size=(40, 52, 3), dtype=np.uint8)
    v = emb.embed_image(img)
    assert v.shape == (16,) and v.dtype == np.float32
    assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-5)
    assert np.allclose(emb.embed_image(img), v)  # deterministic (eval mode)
    other = emb.embed_image(rng.integers(0, 256, size=(40, 52, 3), dtype=np.uint8))
    assert not np.allclose(other, v)
    t = emb.embed_text("green beans")
    assert t.shape == (16,) and not np.allclose(t, emb.embed_text("mashed potatoes"))
    both = emb.embed_image_text(img, "green beans")
    assert both.shape == (32,)
    with FeedbackStore(tmp_path / "fb.sqlite") as store:  # the store takes CLIP vectors as they are
        store.add("skill", both, "skewer")
        hit, sim = store.nearest("skill", emb.embed_image_text(img, "green beans"))
        assert hit.output == "skewer" and sim == pytest.approx(1.0, abs=1e-5)


def test_clip_needs_a_local_checkpoint(tmp_path):
    from modularhil.feedback.clip import ClipEmbedder

    with pytest.raises(FileNotFoundError, match=r"no config\.json"):
        ClipEmbedder(tmp_path)


def test_approximate_index_agrees_with_exact(tmp_path):
    rng = np.random.default_rng(0)
    base = rng.normal(size=(3000, 64)).astype(np.float32)
    with (
        FeedbackStore(tmp_path / "fb.sqlite", approximate_from=1000) as approx,
        FeedbackStore(tmp_path / "fb.sqlite") as exact,
    ):
        for k, v in enumerate(base):
            approx.add("m", v, k)
        queries = base[rng.choice(3000, 200, replace=False)] + rng.normal(
            0, 0.05, size=(200, 64)
        ).astype(np.float32)
        agree = 0
        for q in queries:
            (ea, sa), (ee, se) = approx.nearest("m", q), exact.nearest("m", q)
            agree += ea.id == ee.id
            assert sa <= se + 1e-5
        assert agree / len(queries) >= 0.99
