"""Saving and loading a :class:`MotionGraph` as one file.

DESIGN.md §3: "Everything is saved to one file and loaded without
recomputation."  The file is an uncompressed ``.npz`` (a zip of ``.npy``
arrays, readable by any NumPy) with one extra member ``__header__.json``:
the format name and version, the skeleton, fps, clip names, actions,
metadata, and the SHA-256 of every array.  Writes go to a temporary file in
the same folder, are flushed and fsynced, then renamed over the target, so
an interrupted save never leaves a half-written graph.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ..errors import GraphFileError
from ..motion.skeleton import Skeleton
from .model import MotionGraph

FORMAT = "dodge-graph"
VERSION = 1
_HEADER = "__header__.json"


def _sha(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).view(np.uint8).reshape(-1).data).hexdigest()


def _skeleton_dict(s: Skeleton) -> dict:
    return dict(names=list(s.names), parents=s.parents.tolist(), offsets=s.offsets.tolist(),
                end_sites=[[None if np.isnan(v) else float(v) for v in row] for row in s.end_sites],
                rot_orders=list(s.rot_orders), pos_orders=list(s.pos_orders))


def _skeleton_from(d: dict) -> Skeleton:
    es = np.array([[np.nan if v is None else v for v in row] for row in d["end_sites"]], np.float32)
    return Skeleton(d["names"], d["parents"], d["offsets"], es, d["rot_orders"], d["pos_orders"])


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


def save_graph(graph: MotionGraph, path) -> None:
    """Write ``graph`` to ``path`` atomically (temp file + ``os.replace``)."""
    path = Path(path)
    header = dict(format=FORMAT, version=VERSION, fps=graph.fps,
                  skeleton=_skeleton_dict(graph.skeleton), clip_names=graph.clip_names,
                  actions=_jsonable(graph.actions), meta=_jsonable(graph.meta),
                  arrays={k: dict(dtype=str(v.dtype), shape=list(v.shape), sha256=_sha(v))
                          for k, v in graph.arrays.items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as z:
                z.writestr(_HEADER, json.dumps(header))
                for k, v in graph.arrays.items():
                    with z.open(k + ".npy", "w", force_zip64=True) as m:
                        np.lib.format.write_array(m, np.ascontiguousarray(v), allow_pickle=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def load_graph(path) -> MotionGraph:
    """Load a graph written by :meth:`MotionGraph.save`; nothing is recomputed.

    Raises :class:`~dodge.errors.GraphFileError` naming the file for a missing,
    truncated or corrupted file, another format or an unsupported version.
    """
    path = Path(path)
    if not path.is_file():
        raise GraphFileError(f"{path}: no such graph file")
    try:
        z = zipfile.ZipFile(path, "r")
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
        raise GraphFileError(f"{path}: not a dodge graph file or truncated ({e})") from None
    with z:
        try:
            header = json.loads(z.read(_HEADER).decode("utf-8"))
        except KeyError:
            raise GraphFileError(f"{path}: not a dodge graph file (no {_HEADER})") from None
        except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
            raise GraphFileError(f"{path}: corrupted header ({e})") from None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise GraphFileError(f"{path}: format is {header.get('format')!r}, expected {FORMAT!r}")
        if header.get("version") != VERSION:
            raise GraphFileError(f"{path}: format version {header.get('version')!r}; this dodge "
                                 f"reads version {VERSION}: rebuild the graph with `dodge build`")
        arrays = {}
        for k, info in header["arrays"].items():
            try:
                with z.open(k + ".npy") as m:
                    a = np.lib.format.read_array(io.BufferedReader(m), allow_pickle=False)
            except (KeyError, zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
                raise GraphFileError(f"{path}: array {k!r} is missing or corrupted ({e})") from None
            if list(a.shape) != info["shape"] or str(a.dtype) != info["dtype"] or _sha(a) != info["sha256"]:
                raise GraphFileError(f"{path}: array {k!r} fails its checksum (file corrupted)")
            arrays[k] = a
    try:
        skel = _skeleton_from(header["skeleton"])
        return MotionGraph(arrays, header["fps"], skel, header["clip_names"], header["actions"],
                           header["meta"])
    except (KeyError, TypeError, ValueError) as e:
        raise GraphFileError(f"{path}: header is inconsistent ({e})") from None
