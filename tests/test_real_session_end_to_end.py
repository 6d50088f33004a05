"""The real backends end to end: ``feeding run --backends real --backends-config FILE
--images DIR`` against stub servers that follow the real APIs (an OpenAI-compatible
VLM for M1 and M3, the lab's RT-1 server for M4) and a tiny GroundingDINO for M2, the
person answering and reporting each outcome at the terminal; then ``feeding calibrate
--from-sessions`` fits the four modules from such sessions' log."""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from session_players import ScriptedPerson
from test_grounding_dino_lab import _save, _tiny_model
from test_rt1_lab_api import LabServer
from test_vlm_vocabulary_fallback import ChatServer, chat_completion
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.feeding.backends.config import build_backends, load_backends_config
from modularhil.feeding.confidence import ModuleConfidences
from modularhil.feeding.photos import PhotoWorld
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.session import SessionSpec, run_session
from modularhil.images import write_png
from modularhil.interfaces.sessionlog import SessionLog


@pytest.fixture(autouse=True)
def _local(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def servers(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    food, skill, lab = ChatServer(), ChatServer(), LabServer()
    food.body = chat_completion("chicken", [[("chicken", 0.7), ("rice", 0.2), ("peas", 0.1)]])
    skill.body = chat_completion("skewer", [[("skewer", 0.6), ("scoop", 0.3), ("twirl", 0.1)]])
    tiny = _save(
        _tiny_model(bbox_bias=(0.0, 0.0, 1.5, 1.5)), tmp_path_factory.mktemp("dino") / "checkpoint"
    )
    root = tmp_path_factory.mktemp("real")
    config = root / "backends.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "food_type": {"backend": "vlm", "base_url": food.url, "model": "gpt-4o"},
                "bounding_box": {
                    "backend": "grounding-dino",
                    "checkpoint": str(tiny),
                    "box_threshold": 0.0,
                    "text_threshold": 0.0,
                },
                "skill": {"backend": "vlm", "base_url": skill.url, "model": "gpt-4o"},
                "skill_parameters": {"backend": "rt1", "url": lab.url, "passes": 4},
            }
        )
    )
    photos = root / "photos"
    photos.mkdir()
    plate = generate_plate("thanksgiving", 11)
    for k in range(8):
        write_png(photos / f"{k:03d}.png", plate.image)
        plate = plate.without(plate.visible_items()[0].index)
    yield {"config": config, "photos": photos, "food": food, "skill": skill, "lab": lab}
    food.close(), skill.close(), lab.close()


def test_real_feeding_run_on_photos_with_the_real_servers(servers, tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    # Never Query asks nothing: the person only reports the outcomes (no, then yes)
    r = CliRunner().invoke(
        app,
        [
            "feeding",
            "run",
            "--backends",
            "real",
            "--backends-config",
            str(servers["config"]),
            "--images",
            str(servers["photos"]),
            "--plate",
            "thanksgiving",
            "--method",
            "never",
            "--interface",
            "terminal",
            "--db",
            str(db),
            "--session",
            "E",
            "--bites",
            "2",
            "--no-questionnaire",
            "--no-feedback",
        ],
        input="n\ny\ny\n",
    )
    assert r.exit_code == 0, r.output
    assert "done: 2 of 2 bites acquired, 0 questions" in r.output
    assert r.output.count("Did it work? Type y or n.") == 3
    # the servers were asked as their APIs say: M1 and M3 with logprobs, M4 by batch
    assert all(q["logprobs"] is True for q in servers["food"].requests)
    posts = [q for q in servers["lab"].requests if q["path"] == "/predict_batch"]
    paths = {q["path"] for q in servers["lab"].requests}
    assert {"/health", "/available_combinations"} <= paths  # the start-up check
    batch = json.loads(posts[-1]["raw"])
    assert {"image", "action", "food_type", "batch_size", "enable_dropout"} <= set(batch)
    assert batch["action"] == "skewering" and batch["food_type"] == "chicken"
    with sqlite3.connect(db) as c:
        spec = json.loads(c.execute("SELECT config FROM sessions").fetchone()[0])["spec"]
        outcomes = [
            json.loads(d)["success"]
            for (d,) in c.execute("SELECT data FROM events WHERE kind='execution' ORDER BY seq")
        ]
        files = [
            json.loads(m)["source"]["file"]
            for (m,) in c.execute("SELECT meta FROM frames ORDER BY bite, attempt")
        ]
    assert spec["backends"]["skill_parameters"] == "rt1" and spec["plate_source"] == "photos"
    assert outcomes == [False, True, True]
    assert files == ["000.png", "001.png", "002.png"]  # the next photo after each attempt


def test_real_server_gone_is_one_line_and_the_session_saved(servers, tmp_path: Path) -> None:
    cfg = yaml.safe_load(servers["config"].read_text())
    cfg["skill_parameters"]["url"] = "http://127.0.0.1:9"  # nothing listens there
    bad = tmp_path / "b.yaml"
    bad.write_text(yaml.safe_dump(cfg))
    db = tmp_path / "s.sqlite"
    r = CliRunner().invoke(
        app,
        [
            "feeding",
            "run",
            "--backends",
            "real",
            "--backends-config",
            str(bad),
            "--images",
            str(servers["photos"]),
            "--plate",
            "thanksgiving",
            "--method",
            "never",
            "--interface",
            "terminal",
            "--db",
            str(db),
            "--session",
            "G",
            "--no-questionnaire",
        ],
        input="y\n",
    )
    assert r.exit_code == 1
    last = r.output.strip().splitlines()[-1]
    assert last.startswith("error: ") and last.endswith(
        "; the session is saved: go on with --resume G"
    )
    with sqlite3.connect(db) as c:
        (status,) = c.execute("SELECT status FROM sessions WHERE id='G'").fetchone()
    assert status.startswith("stopped: ")


class Confirming(ScriptedPerson):
    """Accepts the robot's own output for M1/M3, corrects M2/M4 every other time, and
    reports every attempt as a success (photos have no ground truth)."""

    def __init__(self, spec):
        super().__init__(spec)
        self.k = 0

    def raw(self, q):
        self.k += 1
        if q.kind == "outcome":
            return {"outcome": "yes"}
        if q.kind in ("food", "skill"):
            return {q.kind: q.guess_text or q.choices[0]}
        if q.kind == "box":
            box = (q.guess or {}).get("box") or [10, 10, 60, 60]
            w, h = q.size
            if self.k % 2:  # the same box in the other half of the picture: disagrees
                dx = w / 2 if (box[0] + box[2]) / 2 < w / 2 else -w / 2
                box = [box[0] + dx, box[1], box[2] + dx, box[3]]
            return {"box": [min(max(v, 0), (w, h)[i % 2]) for i, v in enumerate(box)]}
        w, h = q.size
        params = (q.guess or {}).get("params")
        if self.k % 2 or params is None:
            return {"points": [1, 1, w - 1, h - 1]}
        ox, oy = q.offset  # the robot's own points, in the shown crop: agrees
        pts = [params[0] - ox, params[1] - oy, params[2] - ox, params[3] - oy]
        return {"points": [min(max(v, 0), (w, h)[i % 2]) for i, v in enumerate(pts)]}


def test_real_calibrate_from_sessions_on_real_backends(servers, tmp_path: Path) -> None:
    config = load_backends_config(servers["config"])
    backends = build_backends(config, lambda: None)
    db = tmp_path / "s.sqlite"
    for n in range(3):
        spec = SessionSpec(
            id=f"C{n}",
            participant="P01",
            plate="thanksgiving",
            method="always",
            bites=2,
            plate_source="photos",
            images=str(servers["photos"]),
            questionnaire=False,
            feedback=False,
            backends=config.describe(),
        )
        person = Confirming(spec)
        with SessionLog(db) as log:
            run_session(
                spec,
                person,
                log=log,
                backends=backends,
                confidences=ModuleConfidences.load(),
                world=lambda replay, spec=spec, log=log, person=person: PhotoWorld(
                    spec.images,
                    plate=spec.plate,
                    session=spec.id,
                    log=log,
                    replay=replay,
                    interface=person,
                ),
            )
    out = tmp_path / "cal"
    r = CliRunner().invoke(
        app,
        [
            "feeding",
            "calibrate",
            "--from-sessions",
            str(db),
            "--out",
            str(out),
            "--min-instances",
            "3",
        ],
    )
    assert r.exit_code == 0, r.output
    fitted = ModuleConfidences.load(out / "feeding_calibration.json")
    assert set(fitted.describe()) == {"food_type", "bounding_box", "skill", "skill_parameters"}
    report = (out / "calibration_report.md").read_text()
    assert "bias" in report.lower()
    assert np.isfinite(fitted.normalised("food_type", 50.0))
