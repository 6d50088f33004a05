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

from modularhil.feedback.embedders import HistogramEmbedder

F32 = npt.NDArray[np.float32]


class FoodEmbedder(HistogramEmbedder):
    """Whole plates: food-pixel colour histogram; crops: :class:`HistogramEmbedder`."""

    def __init__(self, bins: int = 6, min_food_pixels: int = 200) -> None:
        super().__init__()
        self.bins = bins
        self.min_food_pixels = min_food_pixels

    def embed_image(self, image: npt.ArrayLike) -> F32:
        from modularhil.feeding.features import image_foreground, relative_colour

        img = np.asarray(image)
        if img.ndim != 3 or min(img.shape[:2]) < 64:
            return super().embed_image(img)
        mask, plate = image_foreground(img.astype(np.uint8))
        if int(mask.sum()) < self.min_food_pixels:
            return super().embed_image(img)
        rel = np.clip(relative_colour(img.astype(np.uint8), plate)[mask], 0.0, 0.999)
        b = self.bins
        q = (rel * b).astype(int)
        codes = (q[:, 0] * b + q[:, 1]) * b + q[:, 2]
        hist = np.bincount(codes, minlength=b**3).astype(np.float64)
        v = np.sqrt(hist / hist.sum())
        out: F32 = (v / np.linalg.norm(v)).astype(np.float32)
        return out
