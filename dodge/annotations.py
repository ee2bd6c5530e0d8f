"""The public home of the ``dodge-annotations/1`` format (see :mod:`dodge.motion.annotations`).

The implementation lives in :mod:`dodge.motion.annotations` since issue 13:
the graph builder (:mod:`dodge.graph`) needs the annotation rules and
messages, and a module may only import its own layer or lower ones, so the
annotations moved down to the motion layer.  Every public name is re-exported
here, so ``from dodge.annotations import load_annotations`` keeps working and
names the same objects.
"""
from __future__ import annotations

from .motion.annotations import (  # noqa: F401
    FORMAT,
    KINDS,
    NO_DODGES,
    Action,
    Annotations,
    load_annotations,
    mirror_clip_name,
    mirror_note,
    side_from_note,
)
from .motion.annotations import __all__  # noqa: F401
