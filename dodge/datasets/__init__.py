"""Data sets that ship with dodge: the synthetic shadow-boxer (no external files)."""
from .synthetic import (SyntheticConfig, synthetic_boxer, synthetic_boxer_clips,  # noqa: F401
                        synthetic_skeleton)

__all__ = ["SyntheticConfig", "synthetic_skeleton", "synthetic_boxer_clips", "synthetic_boxer"]
