"""An optional approximate nearest-neighbour index for large feedback stores.

faiss (the ``ann`` extra) with an inverted-file index over inner products of unit
vectors (cosine): about sqrt(n) clusters, of which ``nprobe`` are scanned per query.
Exact search (one matrix-vector product) stays the default and the reference;
``benchmarks/feedback.py`` measures speed and recall against it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]


class ApproximateIndex:
    """IVF over unit vectors; ``search`` returns (row, cosine) of the best match."""

    def __init__(self, matrix: F32, nprobe: int = 16) -> None:
        try:
            import faiss
        except ImportError:
            raise ImportError(
                "the approximate index needs the ann extra: pip install 'modularhil[ann]'"
            ) from None
        m = np.ascontiguousarray(matrix, dtype=np.float32)
        self.rows, dim = m.shape
        nlist = max(1, min(4096, int(math.sqrt(self.rows)), self.rows // 39 or 1))
        quantizer = faiss.IndexFlatIP(dim)
        index: Any = faiss.IndexIVFFlat(quantizer, dim, nlist, faiss.METRIC_INNER_PRODUCT)
        index.train(m)
        index.add(m)
        index.nprobe = min(nprobe, nlist)
        self._quantizer = quantizer  # faiss does not own it
        self._index = index

    def search(self, query: F32) -> tuple[int, float]:
        sims, rows = self._index.search(np.asarray(query, dtype=np.float32)[None, :], 1)
        return int(rows[0, 0]), float(sims[0, 0])
