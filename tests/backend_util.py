"""Back ends in tests: run where they can, skip with the reason elsewhere, fail in CI.

Why this file exists (issue 12): no test module may touch OpenCL at import or
collection time (a driver that cannot compile would stop the whole run
there).  Test modules parametrise over back-end *names* and call
:func:`need_backend` (or :func:`need` with their own check) inside the test
or a fixture.  Outside CI a back end that cannot run here skips with the
reason (for OpenCL: the device probe's verdict and what to do); under CI
(``$CI`` set and not ``0``/``false``) it is a failure, because every back
end must run there.
"""
from __future__ import annotations

import os

import pytest


def in_ci() -> bool:
    """Whether the tests run under CI (``$CI`` set to anything but ``""``, ``0``, ``false``)."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def unavailable(msg: str):
    """Skip with ``msg``, or fail under CI."""
    if in_ci():
        pytest.fail(f"in CI every back end must run: {msg}")
    pytest.skip(msg)


def need_backend(name: str, **options):
    """``dodge.backends.get_backend(name, **options)``, or :func:`unavailable`."""
    from dodge.backends import get_backend
    from dodge.errors import BackendUnavailable
    try:
        return get_backend(name, **options)
    except BackendUnavailable as exc:
        unavailable(f"back end {name} unavailable here: {exc}")
