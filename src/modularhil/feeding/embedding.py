"""Embeddings for the feedback store that look at the food, not the plate.

The paper embeds plate images with CLIP. A colour histogram of a whole plate image is
dominated by the plate and table (every plate looks 98% alike), so the offline
embedder histograms only the food pixels (the same foreground the offline models
use), in a Hellinger (square-root) form so the cosine similarity of two plates is
the Bhattacharyya overlap of their food colours. Crops (M3) keep the generic
histogram plus the label's text features.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from modularhil.feedback.embedders import Embedder, HistogramEmbedder
from modularhil.feeding.memo import Memo, content_key

F32 = npt.NDArray[np.float32]


class FoodEmbedder(Embedder):
    """Plate images: food-pixel colour histogram; crops with a label:
    :class:`HistogramEmbedder`'s image and text features."""

    def __init__(self, bins: int = 6, min_food_pixels: int = 200) -> None:
        self.bins = bins
        self.min_food_pixels = min_food_pixels
        self.crops = HistogramEmbedder()

    def embed_image_text(self, image: npt.ArrayLike, text: str) -> F32:
        return self.crops.embed_image_text(image, text)

    def embed_image(self, image: npt.ArrayLike) -> F32:
        """A plate image's food colours (all its pixels' if it shows too little food)."""
        from modularhil.feeding.features import image_foreground, relative_colour
        from modularhil.feeding.frame_cache import PATH

        img = np.asarray(image).astype(np.uint8)
        mask, plate = image_foreground(img)  # the frame's, shared with M1 and M2
        if int(mask.sum()) < self.min_food_pixels:
            mask = np.ones(img.shape[:2], dtype=bool)
        if PATH.windows:  # the same division, at the selected pixels only
            ys, xs = np.nonzero(mask)
            if plate.ndim == 3 and plate.strides[0] == 0:  # one row down every column
                floor = np.maximum(plate[0], 1.0)[xs]
            else:
                floor = np.maximum(plate[ys, xs], 1.0)
            rel = img[ys, xs].astype(np.float64) / floor
        else:
            rel = relative_colour(img, plate)[mask]
        rel = np.clip(rel, 0.0, 0.999)
        b = self.bins
        q = (rel * b).astype(int)
        codes = (q[:, 0] * b + q[:, 1]) * b + q[:, 2]
        hist = np.bincount(codes, minlength=b**3).astype(np.float64)
        v = np.sqrt(hist / hist.sum())
        out: F32 = (v / np.linalg.norm(v)).astype(np.float32)
        return out


class CachedEmbedder(Embedder):
    """Memoises another embedder by input content (a plate image is looked up and
    then stored under the same key; the study replays plates across methods)."""

    def __init__(self, inner: Embedder, max_entries: int = 2048) -> None:
        self.inner = inner
        self._memo: Memo[F32] = Memo(max_entries)

    def embed_image(self, image: npt.ArrayLike) -> F32:
        a = np.asarray(image)
        return self._memo.get(content_key(a, "image"), lambda: self.inner.embed_image(a))

    def embed_image_text(self, image: npt.ArrayLike, text: str) -> F32:
        a = np.asarray(image)
        return self._memo.get(
            content_key(a, "text", text), lambda: self.inner.embed_image_text(a, text)
        )
