"""Persistent retrieval store of human corrections (the paper's RAG feedback).

Every answer a person gives for a module is stored with an embedding of the
module's input; later, a similar input retrieves the stored correction, which
reshapes the module's output distribution instead of asking again.
"""

from modularhil.feedback.embedders import Embedder, HistogramEmbedder, hashed_text_features
from modularhil.feedback.store import FeedbackEntry, FeedbackStore, retrieval_distribution

__all__ = [
    "Embedder",
    "FeedbackEntry",
    "FeedbackStore",
    "HistogramEmbedder",
    "hashed_text_features",
    "retrieval_distribution",
]
