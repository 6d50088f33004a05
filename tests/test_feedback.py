import os
import signal
import sqlite3
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from modularhil.feedback import (
    FeedbackStore,
    HistogramEmbedder,
    hashed_text_features,
    retrieval_distribution,
)

WRITER = textwrap.dedent(
    """
    import sys, numpy as np
    from modularhil.feedback import FeedbackStore
    path, tag, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    rng = np.random.default_rng(abs(hash(tag)) % 2**32)
    with FeedbackStore(path) as store:
        for k in range(n):
            i = store.add("food_type", rng.normal(size=16), {"label": f"{tag}-{k}"}, session=tag)
            print(i, flush=True)
    """
)


def test_retrieval_rule_is_the_papers():
    d = retrieval_distribution("banana", 0.9, ["banana", "rice", "grape"])
    assert d == pytest.approx({"banana": 0.9, "rice": 0.05, "grape": 0.05})
    d = retrieval_distribution("kiwi", 0.8, ["banana", "rice"])
    assert d["kiwi"] == pytest.approx(0.8) and d["banana"] == pytest.approx(0.1)
    assert retrieval_distribution("x", 0.7, ["x"]) == {"x": 1.0}


def test_add_nearest_distribution(tmp_path):
    with FeedbackStore(tmp_path / "fb.sqlite") as store:
        a = np.array([1.0, 0.0, 0.0])
        b = np.array([0.0, 1.0, 0.0])
        store.add("food_type", a, "banana", label="banana", session="s1")
        store.add("food_type", b, "rice")
        store.add("skill", np.ones(5), "scoop")
        hit, sim = store.nearest("food_type", [0.9, 0.1, 0.0])
        assert hit.output == "banana" and hit.session == "s1"
        assert sim == pytest.approx(0.9 / np.hypot(0.9, 0.1), rel=1e-6)
        d = store.distribution(
            "food_type", [0.9, 0.1, 0.0], ["banana", "rice", "grape"], threshold=0.9
        )
        assert d["banana"] == pytest.approx(sim, rel=1e-6)
        assert d["rice"] == pytest.approx((1 - sim) / 2, rel=1e-5)
        assert store.distribution("food_type", [0.5, 0.5, 0.7], ["banana"], threshold=0.95) is None
        assert store.nearest("bounding_box", a) is None
        with pytest.raises(ValueError, match="3-dimensional"):
            store.add("food_type", np.ones(4), "x")
        with pytest.raises(ValueError, match="zeros"):
            store.add("food_type", np.zeros(3), "x")
        assert len(store) == 3 and store.count("food_type") == 2
    with FeedbackStore(tmp_path / "fb.sqlite") as again:  # persistent
        assert again.nearest("skill", np.ones(5))[0].output == "scoop"


def test_search_sees_other_writers(tmp_path):
    p = tmp_path / "fb.sqlite"
    with FeedbackStore(p) as reader, FeedbackStore(p) as writer:
        writer.add("m", [1.0, 0.0], "first")
        assert reader.nearest("m", [1.0, 0.1])[0].output == "first"
        writer.add("m", [0.0, 1.0], "second")
        assert reader.nearest("m", [0.1, 1.0])[0].output == "second"


def test_kill_during_writes_loses_no_committed_entry(tmp_path):
    p = tmp_path / "fb.sqlite"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(p), "w", "100000"], stdout=subprocess.PIPE, text=True
    )
    committed = []
    for line in proc.stdout:
        committed.append(int(line))
        if len(committed) >= 300:
            break
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    con = sqlite3.connect(p)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()
    with FeedbackStore(p) as store:
        assert len(store) >= len(committed)
        for i in committed[-5:]:
            assert store.get(i).output["label"].startswith("w-")


def test_two_processes_writing_at_once(tmp_path):
    p = tmp_path / "fb.sqlite"
    FeedbackStore(p).close()
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, str(p), tag, "200"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for tag in ("a", "b")
    ]
    for pr in procs:
        _, err = pr.communicate(timeout=120)
        assert pr.returncode == 0, err
    with FeedbackStore(p) as store:
        sessions = [e.session for e in store.entries("food_type")]
        assert sessions.count("a") == 200 and sessions.count("b") == 200


def test_export_import_round_trip(tmp_path):
    src = FeedbackStore(tmp_path / "a.sqlite")
    rng = np.random.default_rng(0)
    for k in range(20):
        src.add(
            "m3" if k % 2 else "m1", rng.normal(size=8), {"skill": "skewer", "k": k}, label=f"l{k}"
        )
    n = src.export_jsonl(tmp_path / "fb.jsonl")
    dst = FeedbackStore(tmp_path / "b.sqlite")
    assert dst.import_jsonl(tmp_path / "fb.jsonl") == n == 20
    for e1, e2 in zip(src.entries(), dst.entries(), strict=True):
        assert (e1.module, e1.output, e1.label, e1.created) == (
            e2.module,
            e2.output,
            e2.label,
            e2.created,
        )
        np.testing.assert_allclose(e1.embedding, e2.embedding)
    with pytest.raises(ValueError, match="line 1"):
        dst.import_jsonl(['{"module": "m1"}'])


def test_histogram_embedder():
    emb = HistogramEmbedder()
    rng = np.random.default_rng(0)
    red = np.zeros((40, 60, 3), dtype=np.uint8)
    red[..., 0] = 200
    red2 = red.copy()
    red2[::7, ::5, 1] = 40  # a little texture
    green = np.zeros((50, 50, 3), dtype=np.uint8)
    green[..., 1] = 180
    v_red, v_red2, v_green = emb.embed_image(red), emb.embed_image(red2), emb.embed_image(green)
    assert v_red.dtype == np.float32 and np.linalg.norm(v_red) == pytest.approx(1.0, abs=1e-6)
    assert float(v_red @ v_red2) > float(v_red @ v_green)
    assert np.array_equal(emb.embed_image(red), v_red)  # deterministic
    noise = rng.integers(0, 256, size=(30, 30, 3), dtype=np.uint8)
    assert emb.embed_image(noise).shape == v_red.shape
    t1, t2 = hashed_text_features("green beans"), hashed_text_features("Green  beans!")
    assert np.array_equal(t1, t2)
    both = emb.embed_image_text(red, "cherry tomato")
    assert both.shape[0] == v_red.shape[0] + 64
    with pytest.raises(ValueError):
        emb.embed_image(np.zeros((4, 4)))
