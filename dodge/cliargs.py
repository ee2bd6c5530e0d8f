"""Options every ``dodge`` command spells the same way, and optional extras.

The command line (:mod:`dodge.cli`) is driven from scripts, so one spelling
per option across commands: input files are positional, a count of random
balls is ``--random N``, lists of names are space-separated (commas are
accepted too).  An old spelling stays as a deprecated alias that still works
and says what to write instead (:class:`DeprecatedAlias`).  ``--quiet`` and
``--json`` are handled once, in :func:`dodge.cli.main`.  An optional extra
that a command needs is checked before any work starts
(:func:`require_extra`).
"""
from __future__ import annotations

import argparse
import importlib.util
import sys

__all__ = ["DeprecatedAlias", "ExtraMissing", "add_output_args", "names_list",
           "require_extra"]


class ExtraMissing(RuntimeError):
    """A command needs an optional dependency that is not installed."""


def require_extra(module: str, extra: str, command: str) -> None:
    """Raise :class:`ExtraMissing` naming ``pip install dodge[extra]`` when
    ``module`` cannot be imported (checked without importing it)."""
    if importlib.util.find_spec(module) is None:
        raise ExtraMissing(f"{command} needs {module}, which is not installed: "
                           f"pip install 'dodge[{extra}]'")


class DeprecatedAlias(argparse.Action):
    """An old option spelling: stores like ``new`` and prints one line saying so.

    ``p.add_argument("-n", action=DeprecatedAlias, dest="random", new="--random", type=int)``
    """

    def __init__(self, option_strings, dest, new: str, **kw):
        self.new = new
        kw.setdefault("help", f"deprecated spelling of {new}")
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"dodge: {option_string} is deprecated, write {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def names_list(values) -> list:
    """``["numba", "opencl"]`` from space- and/or comma-separated words."""
    if isinstance(values, str):
        values = [values]
    return [w for v in values for w in v.split(",") if w]


def add_output_args(p) -> None:
    """``--quiet`` (only warnings and errors, on stderr) and ``--json`` (one JSON
    object on stdout; the usual text goes to stderr unless ``--quiet``)."""
    p.add_argument("--quiet", "-q", action="store_true",
                   help="print nothing but warnings and errors (no progress)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object with the results on stdout")
