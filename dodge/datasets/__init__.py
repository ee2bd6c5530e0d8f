"""Data sets that ship with dodge: the synthetic shadow-boxer (no external files)."""
from .synthetic import (SyntheticConfig, SyntheticTake, synthetic_boxer,  # noqa: F401
                        synthetic_boxer_clips, synthetic_skeleton, synthetic_takes)

__all__ = ["SyntheticConfig", "SyntheticTake", "synthetic_skeleton", "synthetic_takes",
           "synthetic_boxer_clips", "synthetic_boxer"]
