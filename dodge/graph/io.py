"""Saving and loading a :class:`MotionGraph` as one file.

DESIGN.md §3: "Everything is saved to one file and loaded without
recomputation."  The file is an uncompressed ``.npz`` (a zip of ``.npy``
arrays, readable by any NumPy) with one extra member ``__header__.json``:
the format name and version, the skeleton, fps, clip names, actions,
metadata, the SHA-256 of every array and the dodge version that wrote it.
Writes go to a temporary file in the same folder, are flushed and fsynced,
then renamed over the target, so an interrupted save never leaves a
half-written graph (a killed process may leave its ``.tmp`` file behind).

Loading raises only :class:`~dodge.errors.GraphFileError` for a bad file:
whatever the zip or ``.npy`` readers raise on a truncated or corrupted file
is turned into it, and the arrays this format version needs are checked
(:data:`REQUIRED`) so that a file from an incompatible dodge is refused at
load time, not deep inside a search.
"""
from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path
from tokenize import TokenError

import numpy as np

from .. import __version__
from .._atomic import atomic_open
from ..errors import GraphFileError
from ..motion.skeleton import Skeleton
from .model import MotionGraph

FORMAT = "dodge-graph"
VERSION = 1
_HEADER = "__header__.json"

#: Arrays every graph of this format version holds: name → (dtype, ndim).
REQUIRED = {
    **{k: ("int32", 1) for k in ("node_clip", "node_frame", "edge_src", "edge_dst", "edge_clip",
                                  "edge_frame0", "edge_clip_to", "edge_frame_to", "edge_dodge",
                                  "edge_attack", "frame_offsets", "out_offsets", "out_edges")},
    "edge_kind": ("int8", 1), "edge_flags": ("uint8", 1), "edge_cost": ("float32", 1),
    "edge_end": ("float32", 2), "edge_dodge_t": ("float32", 2), "edge_attack_t": ("float32", 2),
    "frame_root": ("float32", 2), "frame_rot": ("float32", 3),
}

#: What the zip and .npy readers raise on a damaged file (a flipped byte can mark
#: a member encrypted (RuntimeError), name an unknown compression method
#: (NotImplementedError) or break the .npy header's Python literal (SyntaxError,
#: TokenError)).
_READ_ERRORS = (KeyError, zipfile.BadZipFile, ValueError, OSError, EOFError, RuntimeError,
                NotImplementedError, SyntaxError, TokenError, MemoryError, OverflowError)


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
    header = dict(format=FORMAT, version=VERSION, writer=f"dodge {__version__}", fps=graph.fps,
                  skeleton=_skeleton_dict(graph.skeleton), clip_names=graph.clip_names,
                  actions=_jsonable(graph.actions), meta=_jsonable(graph.meta),
                  arrays={k: dict(dtype=str(v.dtype), shape=list(v.shape), sha256=_sha(v))
                          for k, v in graph.arrays.items()})
    with atomic_open(path, "wb") as f:
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as z:
            z.writestr(_HEADER, json.dumps(header))
            for k, v in graph.arrays.items():
                with z.open(k + ".npy", "w", force_zip64=True) as m:
                    np.lib.format.write_array(m, np.ascontiguousarray(v), allow_pickle=False)


def _check_arrays(path, arrays: dict, writer: str) -> None:
    """GraphFileError unless ``arrays`` hold :data:`REQUIRED` with consistent lengths."""
    for k, (dt, nd) in REQUIRED.items():
        a = arrays.get(k)
        if a is None or str(a.dtype) != dt or a.ndim != nd:
            got = "missing" if a is None else f"{a.dtype} with {a.ndim} dimensions"
            raise GraphFileError(f"{path}: array {k!r} is {got}, format version {VERSION} needs "
                                 f"{dt} with {nd}; written by an incompatible dodge ({writer}): "
                                 "rebuild the graph with `dodge build`")
    E, N = len(arrays["edge_src"]), len(arrays["node_clip"])
    lengths = {k: E for k in REQUIRED if k.startswith("edge_")}
    lengths.update(node_frame=N, frame_offsets=E + 1, out_offsets=N + 1, out_edges=E)
    for k, n in lengths.items():
        if len(arrays[k]) != n:
            raise GraphFileError(f"{path}: array {k!r} has {len(arrays[k])} rows, expected {n} "
                                 "(inconsistent file)")
    F = int(arrays["frame_offsets"][-1])
    if len(arrays["frame_root"]) != F or len(arrays["frame_rot"]) != F:
        raise GraphFileError(f"{path}: frame_offsets ends at {F} but frame_root/frame_rot hold "
                             f"{len(arrays['frame_root'])}/{len(arrays['frame_rot'])} frames")
    ft = arrays.get("frame_trans")
    want = arrays["frame_rot"].shape[:2] + (3,)
    if ft is not None and (ft.dtype != np.float32 or ft.shape != want):
        raise GraphFileError(f"{path}: array 'frame_trans' is {ft.dtype} {ft.shape}, expected "
                             f"float32 {want} (inconsistent file)")


def load_graph(path) -> MotionGraph:
    """Load a graph written by :meth:`MotionGraph.save`; nothing is recomputed.

    Raises :class:`~dodge.errors.GraphFileError` naming the file for a missing,
    truncated or corrupted file, another format, an unsupported version or
    arrays that this version cannot use (see :data:`REQUIRED`).
    """
    path = Path(path)
    if not path.is_file():
        raise GraphFileError(f"{path}: no such graph file")
    try:
        z = zipfile.ZipFile(path, "r")
    except _READ_ERRORS as e:
        raise GraphFileError(f"{path}: not a dodge graph file or truncated ({e})") from None
    with z:
        try:
            header = json.loads(z.read(_HEADER).decode("utf-8"))
        except KeyError:
            raise GraphFileError(f"{path}: not a dodge graph file (no {_HEADER})") from None
        except _READ_ERRORS as e:
            raise GraphFileError(f"{path}: corrupted header ({e})") from None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            fmt = header.get("format") if isinstance(header, dict) else None
            raise GraphFileError(f"{path}: format is {fmt!r}, expected {FORMAT!r}")
        writer = str(header.get("writer", "a dodge from before 0.1"))
        if header.get("version") != VERSION:
            raise GraphFileError(f"{path}: format version {header.get('version')!r} "
                                 f"(written by {writer}); this dodge reads version {VERSION}: "
                                 "rebuild the graph with `dodge build`")
        infos = header.get("arrays")
        if not isinstance(infos, dict) or not all(isinstance(v, dict) for v in infos.values()):
            raise GraphFileError(f"{path}: header has no valid 'arrays' table")
        arrays = {}
        for k, info in infos.items():
            try:
                with z.open(k + ".npy") as m:
                    a = np.lib.format.read_array(io.BufferedReader(m), allow_pickle=False)
            except _READ_ERRORS as e:
                raise GraphFileError(f"{path}: array {k!r} is missing or corrupted ({e})") from None
            if (list(a.shape) != info.get("shape") or str(a.dtype) != info.get("dtype")
                    or _sha(a) != info.get("sha256")):
                raise GraphFileError(f"{path}: array {k!r} fails its checksum (file corrupted)")
            arrays[k] = a
    _check_arrays(path, arrays, writer)
    try:
        skel = _skeleton_from(header["skeleton"])
        return MotionGraph(arrays, header["fps"], skel, header["clip_names"], header["actions"],
                           header["meta"])
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as e:
        raise GraphFileError(f"{path}: header is inconsistent ({e})") from None
