"""A CLIP embedder (transformers' CLIPModel) loaded from a local checkpoint folder.

Needs the ``clip`` extra (torch==2.13.0, transformers, pillow); nothing is
downloaded: the folder must hold the model, its tokenizer and its image-processor
files (``save_pretrained`` output), and loading runs with ``local_files_only``.
Images go through CLIP's vision tower and projection, text through the text tower;
image + text embeddings are the two unit vectors side by side (then normalised), so
both the look of the crop and the food label count, as in the paper's M3 store.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from modularhil.feedback.embedders import Embedder, _as_rgb

F32 = npt.NDArray[np.float32]


def _require() -> tuple[Any, Any]:
    try:
        import torch
        import transformers
    except ImportError as e:
        raise ImportError(
            "the CLIP embedder needs the clip extra: pip install 'modularhil[clip]' "
            f"({e.name} is missing)"
        ) from None
    return torch, transformers


class ClipEmbedder(Embedder):
    def __init__(self, checkpoint: str | Path, device: str = "cpu") -> None:
        path = Path(checkpoint)
        if not (path / "config.json").exists():
            raise FileNotFoundError(f"{path}: not a CLIP checkpoint folder (no config.json)")
        torch, tf = _require()
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        self._torch = torch
        self.device = device
        self.model = tf.CLIPModel.from_pretrained(path, local_files_only=True).to(device).eval()
        self.processor = tf.CLIPImageProcessor.from_pretrained(path, local_files_only=True)
        self.tokenizer = tf.CLIPTokenizer.from_pretrained(path, local_files_only=True)

    def _unit(self, t: Any) -> F32:
        v = t.detach().cpu().numpy().astype(np.float32).reshape(-1)
        n = float(np.linalg.norm(v))
        out: F32 = v / n if n else v
        return out

    def embed_image(self, image: npt.ArrayLike) -> F32:
        rgb = (_as_rgb(image) * 255).round().astype(np.uint8)
        with self._torch.no_grad():
            px = self.processor(images=[rgb], return_tensors="pt")["pixel_values"].to(self.device)
            pooled = self.model.vision_model(pixel_values=px).pooler_output
            return self._unit(self.model.visual_projection(pooled)[0])

    def embed_text(self, text: str) -> F32:
        with self._torch.no_grad():
            tokens = self.tokenizer([text], return_tensors="pt", padding=True, truncation=True)
            tokens = {k: v.to(self.device) for k, v in tokens.items()}
            pooled = self.model.text_model(**tokens).pooler_output
            return self._unit(self.model.text_projection(pooled)[0])

    def embed_image_text(self, image: npt.ArrayLike, text: str) -> F32:
        v = np.concatenate([self.embed_image(image), self.embed_text(text)])
        out: F32 = (v / np.linalg.norm(v)).astype(np.float32)
        return out
