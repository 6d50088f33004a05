"""M2 as GroundingDINO (transformers) loaded from a local checkpoint folder.

Needs the ``clip`` extra (torch, transformers, pillow); nothing is downloaded: the
folder must hold the model and its processor (``save_pretrained`` output, e.g. a
copy of IDEA-Research/grounding-dino-tiny), and loading runs with
``local_files_only``. The prompt is the lower-cased label and a dot, as GroundingDINO
expects. The score of a box is GroundingDINO's usual one, the largest sigmoid over
the prompt's token positions; a box is kept when that exceeds ``box_threshold`` and
at least one of the label's own tokens (not [CLS]/[SEP]/".") exceeds
``text_threshold``: with a one-label prompt that is what "the box's phrase is this
label" means, so a box lit only by punctuation is not reported as the food.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from modularhil.feeding.backends.base import U8, Detection

F64 = npt.NDArray[np.float64]


def _require() -> tuple[Any, Any, Any]:
    try:
        import PIL.Image
        import torch
        import transformers
    except ImportError as e:
        raise ImportError(
            "the GroundingDINO box backend needs the clip extra: "
            f"pip install 'modularhil[clip]' ({e.name} is missing)"
        ) from None
    return torch, transformers, PIL.Image


def grounded_detections(
    probs: npt.ArrayLike,
    boxes_cxcywh: npt.ArrayLike,
    label_tokens: npt.ArrayLike,
    image_size: tuple[int, int],
    box_threshold: float,
    text_threshold: float,
    max_boxes: int,
) -> list[Detection]:
    """GroundingDINO's raw outputs for one image -> pixel boxes, best score first.

    ``probs`` (queries, text positions) are sigmoid scores, ``boxes_cxcywh``
    (queries, 4) are relative (cx, cy, w, h), ``label_tokens`` (text positions,) marks
    the label's own tokens, ``image_size`` is (h, w). Boxes are clipped to the image;
    boxes empty after clipping are dropped; ties keep query order.
    """
    p = np.asarray(probs, dtype=np.float64)
    b = np.asarray(boxes_cxcywh, dtype=np.float64)
    mask = np.asarray(label_tokens, dtype=bool)
    if p.ndim != 2 or b.shape != (p.shape[0], 4) or mask.shape != (p.shape[1],):
        raise ValueError(
            f"shape mismatch: probs {p.shape}, boxes {b.shape}, label_tokens {mask.shape}"
        )
    h, w = image_size
    scores = p.max(axis=1, initial=0.0)
    label_best = np.where(mask[None, :], p, 0.0).max(axis=1, initial=0.0)
    keep = (scores > box_threshold) & (label_best > text_threshold) & np.isfinite(b).all(axis=1)
    cx, cy, bw, bh = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    x1 = np.clip((cx - bw / 2) * w, 0, w)
    x2 = np.clip((cx + bw / 2) * w, 0, w)
    y1 = np.clip((cy - bh / 2) * h, 0, h)
    y2 = np.clip((cy + bh / 2) * h, 0, h)
    keep &= (x2 > x1) & (y2 > y1)
    order = [int(i) for i in np.argsort(-scores, kind="stable") if keep[i]][: max(max_boxes, 0)]
    return [
        Detection(
            (float(x1[i]), float(y1[i]), float(x2[i]), float(y2[i])),
            float(np.clip(scores[i], 0.0, 1.0)),
        )
        for i in order
    ]


class GroundingDinoBoxBackend:
    """M2: boxes of a food label in the plate image, with GroundingDINO's scores."""

    def __init__(
        self,
        checkpoint: str | Path,
        box_threshold: float = 0.25,
        text_threshold: float = 0.25,
        device: str = "cpu",
        max_boxes: int = 10,
    ) -> None:
        path = Path(checkpoint)
        if not path.exists():
            raise FileNotFoundError(f"GroundingDINO checkpoint {path} does not exist")
        if not (path / "config.json").exists():
            raise FileNotFoundError(
                f"{path}: not a GroundingDINO checkpoint folder (no config.json)"
            )
        torch, tf, image = _require()
        self._torch, self._image = torch, image
        self.checkpoint = path
        self.box_threshold = box_threshold
        self.text_threshold = text_threshold
        self.device = device
        self.max_boxes = max_boxes
        self.processor = tf.AutoProcessor.from_pretrained(path, local_files_only=True)
        self.model = (
            tf.AutoModelForZeroShotObjectDetection.from_pretrained(path, local_files_only=True)
            .to(device)
            .eval()
        )
        # Not the label: [CLS], [SEP], padding and the dot; an unknown word ([UNK]) is.
        tokenizer = self.processor.tokenizer
        unk = tokenizer.unk_token_id
        dot = tokenizer.convert_tokens_to_ids(".")
        self._skip_ids = (set(tokenizer.all_special_ids) | {dot}) - {unk}

    @staticmethod
    def prompt(label: str) -> str:
        return f"{label.strip().lower()}."

    def detect(self, image: U8, label: str) -> list[Detection]:
        a = np.asarray(image)
        if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
            raise ValueError(f"expected an (H, W, 3) image, got shape {a.shape}")
        if not label.strip():
            raise ValueError("label must not be empty")
        torch = self._torch
        pil = self._image.fromarray(np.ascontiguousarray(a, dtype=np.uint8))
        inputs = self.processor(images=pil, text=self.prompt(label), return_tensors="pt")
        inputs = {k: v.to(self.device) for k, v in inputs.items()}
        with torch.no_grad():
            out = self.model(**inputs)
        probs = torch.sigmoid(out.logits[0].float()).cpu().numpy()
        boxes = out.pred_boxes[0].float().cpu().numpy()
        ids = inputs["input_ids"][0].cpu().tolist()[: probs.shape[1]]
        label_tokens = np.zeros(probs.shape[1], dtype=bool)
        label_tokens[: len(ids)] = [i not in self._skip_ids for i in ids]
        return grounded_detections(
            probs,
            boxes,
            label_tokens,
            (int(a.shape[0]), int(a.shape[1])),
            self.box_threshold,
            self.text_threshold,
            self.max_boxes,
        )
