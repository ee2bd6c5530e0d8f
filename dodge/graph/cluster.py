"""The transition scan on a Dask cluster: split into tiles, run, merge (issue 14).

Why it exists: the Kovar distance matrix of hours of motion capture takes
hours on one core (DESIGN.md §4 "Motion graph", §6 build time against
minutes of mocap).  STYLE.md habit 7: the distributed layer is thin.
:func:`map_tiles` sends the prepared :class:`~dodge.graph.library.FrameLibrary`
to every worker once, runs :func:`~dodge.graph.library.tile_minima` (the
single-machine function) on each tile there, and returns the tile results in
tile order; :func:`dodge.graph.transitions.find_transitions` merges them
exactly as it merges local tiles, so the graph equals the local build.

Only the library (about ``3 F J' 8`` bytes plus ``5 G 8``; 0.3 GiB for
500,000 frames of a 24-joint skeleton) and the candidates of each tile
travel.  Each worker task limits numba to one thread (start the workers with
``--nthreads 1`` and one process per core; ``docs/large-builds.md``).  Dask
is imported only here.
"""
from __future__ import annotations

__all__ = ["map_tiles"]


def _run_tile(tile, lib, n, threshold, backend):
    """One tile on a worker, numba on this worker thread only."""
    try:
        import numba
        numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover - numba is a dependency
        pass
    from .library import tile_minima
    return tile_minima(lib, tile, n, threshold, backend)


def map_tiles(scheduler, lib, tiles, n, threshold, backend="numba") -> list:
    """Run :func:`dodge.graph.library.tile_minima` on every tile on a Dask cluster.

    Parameters
    ----------
    scheduler : str or dask.distributed.Client
        A scheduler address (``"tcp://host:8786"``; a client is opened and
        closed here) or an open client (left open).
    lib : FrameLibrary
    tiles : list of (r0, r1, c0, c1)
    n, threshold, backend
        As :func:`~dodge.graph.library.tile_minima`.

    Returns
    -------
    list
        One ``(gi, gj, dist, stats)`` per tile, in the order of ``tiles``.
    """
    try:
        from dask.distributed import Client
    except ImportError as exc:  # pragma: no cover - dask is installed with the project
        raise ImportError("find_transitions(scheduler=...) needs dask.distributed "
                          "(pip install 'dask[distributed]')") from exc
    own = not isinstance(scheduler, Client)
    if own and not isinstance(scheduler, str):
        raise TypeError(f"scheduler must be an address string or a dask.distributed.Client, "
                        f"got {type(scheduler).__name__}")
    client = Client(scheduler) if own else scheduler
    try:
        if not tiles:
            return []
        lib_f = client.scatter(lib, broadcast=True)
        futs = client.map(_run_tile, list(tiles), lib=lib_f, n=int(n),
                          threshold=float(threshold), backend=backend, pure=False)
        return client.gather(futs)
    finally:
        if own:
            client.close()
