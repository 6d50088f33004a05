"""Analysis of feeding study sessions (simulated or real): metrics, tests, charts."""

from modularhil.feeding.analysis.statistics import (
    METRICS,
    SUBJECTIVE,
    per_plate,
    subjective,
    summarise,
    wilcoxon,
)

__all__ = ["METRICS", "SUBJECTIVE", "per_plate", "subjective", "summarise", "wilcoxon"]
