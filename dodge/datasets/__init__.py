"""Data sets that ship with dodge: the synthetic shadow-boxer (no external files).

See :mod:`dodge.datasets.synthetic`; DESIGN.md §3 takes its clips and
annotations as the input of the offline build.
"""
from .synthetic import (
    SyntheticConfig,
    SyntheticTake,
    synthetic_boxer,
    synthetic_boxer_clips,
    synthetic_skeleton,
    synthetic_takes,
)

__all__ = [
    "SyntheticConfig",
    "SyntheticTake",
    "synthetic_boxer",
    "synthetic_boxer_clips",
    "synthetic_skeleton",
    "synthetic_takes",
]
