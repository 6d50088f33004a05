"""Embedders for the feedback store: image, and image + text.

:class:`HistogramEmbedder` needs no model weights: a colour histogram and a
gradient-orientation histogram of the image resized to a fixed size, plus a hashed
bag of words for text; deterministic on every machine.
"""

from __future__ import annotations

import re
import zlib
from abc import ABC, abstractmethod

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]


class Embedder(ABC):
    """Turns a module's input into a vector for similarity search."""

    @abstractmethod
    def embed_image(self, image: npt.ArrayLike) -> F32:
        """An (H, W, 3) RGB image (uint8 or floats in [0, 1]) -> a vector."""

    @abstractmethod
    def embed_image_text(self, image: npt.ArrayLike, text: str) -> F32:
        """An image and its label text (e.g. a box crop and a food name) -> a vector."""


def _as_rgb(image: npt.ArrayLike) -> npt.NDArray[np.float64]:
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] not in (3, 4) or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"expected an (H, W, 3) image, got shape {a.shape}")
    a = a[..., :3].astype(np.float64)
    if a.max(initial=0.0) > 1.0:
        a = a / 255.0
    return np.clip(a, 0.0, 1.0)


def _resize(a: npt.NDArray[np.float64], size: int) -> npt.NDArray[np.float64]:
    h, w = a.shape[:2]
    ys = (np.arange(size) * h // size).clip(0, h - 1)
    xs = (np.arange(size) * w // size).clip(0, w - 1)
    out: npt.NDArray[np.float64] = a[ys][:, xs]
    return out


def hashed_text_features(text: str, dim: int = 64) -> F32:
    """Bag of lower-case words hashed (CRC32) into ``dim`` buckets, L2-normalised."""
    v = np.zeros(dim, dtype=np.float32)
    for word in re.findall(r"[a-z0-9]+", text.lower()):
        v[zlib.crc32(word.encode()) % dim] += 1.0
    n = float(np.linalg.norm(v))
    out: F32 = v / n if n else v
    return out


class HistogramEmbedder(Embedder):
    """Colour (4x4x4 joint RGB bins) and gradient (8 orientations) histograms."""

    def __init__(
        self, size: int = 32, colour_bins: int = 4, orientations: int = 8, text_dim: int = 64
    ):
        self.size = size
        self.colour_bins = colour_bins
        self.orientations = orientations
        self.text_dim = text_dim

    def embed_image(self, image: npt.ArrayLike) -> F32:
        a = _resize(_as_rgb(image), self.size)
        b = self.colour_bins
        q = np.minimum((a * b).astype(int), b - 1)
        codes = (q[..., 0] * b + q[..., 1]) * b + q[..., 2]
        colour = np.bincount(codes.ravel(), minlength=b**3).astype(np.float64)
        colour /= colour.sum()
        grey = a.mean(axis=2)
        gy, gx = np.gradient(grey)
        mag = np.hypot(gx, gy)
        ang = (np.arctan2(gy, gx) % np.pi) / np.pi
        o = np.minimum((ang * self.orientations).astype(int), self.orientations - 1)
        grad = np.bincount(o.ravel(), weights=mag.ravel(), minlength=self.orientations)
        total = grad.sum()
        grad = grad / total if total > 0 else grad
        v = np.concatenate([colour, 0.5 * grad, [0.25 * float(mag.mean())]]).astype(np.float32)
        n = float(np.linalg.norm(v))
        out: F32 = v / n if n else v
        return out

    def embed_image_text(self, image: npt.ArrayLike, text: str) -> F32:
        v = np.concatenate([self.embed_image(image), hashed_text_features(text, self.text_dim)])
        out: F32 = (v / np.linalg.norm(v)).astype(np.float32)
        return out
