"""The exception types that dodge documents.

Every loader raises one of these with a message that names the file and,
where there is one, the line or the field.  They derive from ``ValueError``
so that code catching bad input generically still works.
"""
from __future__ import annotations


class DodgeError(Exception):
    """Base class of dodge's own errors."""


class BVHError(DodgeError, ValueError):
    """A BVH file is malformed.  ``str(err)`` is ``"<file>:<line>: <what>"``.

    Attributes: ``path`` (str or None), ``line`` (1-based int or None),
    ``reason`` (str).
    """

    def __init__(self, reason: str, path=None, line=None):
        self.path = None if path is None else str(path)
        self.line = line
        self.reason = reason
        where = self.path or "<bvh>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {reason}")


class AnnotationError(DodgeError, ValueError):
    """An annotation file is malformed; the message names file, clip and entry."""


class GraphFileError(DodgeError, ValueError):
    """A saved graph file is truncated, corrupted or of another format version."""


class BackendUnavailable(DodgeError, RuntimeError):
    """A back end was asked for by name but cannot run on this machine."""


class QueryError(DodgeError, ValueError):
    """One query of a batch cannot be searched (a state that does not fit the graph, an
    attack beyond the horizon).  ``str(err)`` is ``"query <i>: <reason>"``.

    Attributes: ``query`` (int, the query's index in the batch the caller passed),
    ``reason`` (str).
    """

    def __init__(self, query: int, reason: str):
        self.query = int(query)
        self.reason = reason
        super().__init__(f"query {self.query}: {reason}")

    def shifted(self, first: int) -> "QueryError":
        """The same error for a block whose first query is query ``first`` of the batch."""
        return QueryError(self.query + int(first), self.reason)
