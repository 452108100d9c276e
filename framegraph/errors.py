"""The exception tree of framegraph.

Every error the library raises derives from :class:`FrameGraphError` and carries a
stable machine-readable ``code`` (the same string the REST API puts in
``{"error": {"code": ...}}``) plus structured ``details``. Builtin bases are kept
where they fit, so ``except ValueError`` and ``except LookupError`` still work::

    FrameGraphError
    ├── InvalidInputError (ValueError)            code "invalid_input"
    │   ├── InvalidTransformError                 code "invalid_transform"
    │   ├── InvalidFrameNameError                 code "invalid_input"
    │   └── PointAtInfinityError                  code "invalid_input"
    ├── FrameNotFoundError (LookupError)          code "frame_not_found"
    ├── EdgeNotFoundError (LookupError)           code "edge_not_found"
    ├── NoPathError (LookupError)                 code "no_path"
    ├── NotInvertibleError (ValueError)           code "not_invertible"
    ├── ConflictError                             (a write that contradicts the graph)
    │   ├── ParentConflictError                   code "parent_conflict"
    │   ├── CycleError                            code "cycle"
    │   ├── EdgeKindConflictError                 code "edge_kind_conflict"
    │   └── StampTooOldError                      code "stamp_too_old"
    ├── ExtrapolationError (LookupError)          code "extrapolation"
    │   └── StaleTransformError                   code "stale"
    │   ├── InvalidURDFError                      code "invalid_urdf"
    │   └── JointLimitError                       code "joint_limit"
    ├── RobotNotFoundError (LookupError)          code "robot_not_found"
    ├── JointNotFoundError (LookupError)          code "joint_not_found"
    ├── RobotConflictError                        code "robot_conflict"
    ├── LimitExceededError                        code "payload_too_large"
    ├── UnauthorizedError                         code "unauthorized"
    ├── ServiceUnavailableError (ConnectionError) code "unavailable"
    └── StoreError                                code "store_error"
        └── WriteConflictError                    code "write_conflict"

The HTTP layer maps ``code`` to a status in one table, and the Python client rebuilds
the class from the code with :func:`error_from_code`.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "FrameGraphError",
    "InvalidInputError",
    "InvalidTransformError",
    "InvalidFrameNameError",
    "PointAtInfinityError",
    "FrameNotFoundError",
    "EdgeNotFoundError",
    "NoPathError",
    "NotInvertibleError",
    "ExtrapolationError",
    "StaleTransformError",
    "ConflictError",
    "ParentConflictError",
    "CycleError",
    "EdgeKindConflictError",
    "StampTooOldError",
    "LimitExceededError",
    "UnauthorizedError",
    "ServiceUnavailableError",
    "StoreError",
    "WriteConflictError",
    "InvalidURDFError",
    "JointLimitError",
    "RobotNotFoundError",
    "JointNotFoundError",
    "RobotConflictError",
    "UploadNotFoundError",
    "error_from_code",
]


class FrameGraphError(Exception):
    """Base class of every framegraph error.

    Parameters
    ----------
    message : str
        A sentence a person understands, naming the frame, field or value at fault.
    **details
        JSON-safe structured fields (``frame``, ``target``, ``source``, ``edge``, ...).
    """

    code = "error"

    def __init__(self, message: str, **details: Any) -> None:
        super().__init__(message)
        self.message = message
        self.details = details

    def to_dict(self) -> dict[str, Any]:
        """The JSON error body ``{"code", "message", "type", ...details}``.

        ``type`` is the exception class name, so a client can rebuild a subclass that
        shares its code (``InvalidFrameNameError`` is an ``invalid_input``).
        """
        return {"code": self.code, "message": self.message, "type": type(self).__name__,
                **self.details}

    def __reduce__(self):  # keep details through pickling (threads, multiprocessing)
        return (_rebuild, (type(self), self.message, self.details))


def _rebuild(cls, message, details):
    return cls(message, **details)


class InvalidInputError(FrameGraphError, ValueError):
    """An argument has the wrong shape, type or value (NaN, inf, out of range)."""

    code = "invalid_input"


class InvalidTransformError(InvalidInputError):
    """A matrix is not a valid transform of the kind declared (or of any kind)."""

    code = "invalid_transform"


class InvalidFrameNameError(InvalidInputError):
    """A frame name breaks the naming rules (1-128 chars of ``[A-Za-z0-9_.-/]``)."""

    code = "invalid_input"


class PointAtInfinityError(InvalidInputError):
    """A homogeneous point with ``h = 0`` (a direction) has no real coordinates."""

    code = "invalid_input"


class FrameNotFoundError(FrameGraphError, LookupError):
    """A frame name is not in the graph."""

    code = "frame_not_found"


class EdgeNotFoundError(FrameGraphError, LookupError):
    """No edge ``parent -> child`` exists."""

    code = "edge_not_found"


class NoPathError(FrameGraphError, LookupError):
    """Two frames are in separate components of the graph."""

    code = "no_path"


class NotInvertibleError(FrameGraphError, ValueError):
    """A transform (or an edge walked backwards) has no inverse."""

    code = "not_invertible"


class ExtrapolationError(FrameGraphError, LookupError):
    """A time outside the history of a dynamic edge was requested."""

    code = "extrapolation"


class StaleTransformError(ExtrapolationError):
    """A dynamic edge has received no sample for longer than its time-to-live."""

    code = "stale"


class ConflictError(FrameGraphError):
    """A write that contradicts what the graph holds; nothing was changed."""

    code = "conflict"


class ParentConflictError(ConflictError):
    """A tree edge into a frame that already has another tree parent.

    ``details``: ``child``, ``current_parent``, ``parent`` (the one asked for).
    """

    code = "parent_conflict"


class CycleError(ConflictError):
    """A tree edge that would close a cycle of tree edges (``details["frames"]``)."""

    code = "cycle"


class EdgeKindConflictError(ConflictError):
    """A write that would turn an edge into another kind (static <-> dynamic, tree <->
    redundant) without ``replace``; ``details``: ``parent``, ``child``, ``edge`` (what it
    is), ``sent`` (what the write asked for)."""

    code = "edge_kind_conflict"


class StampTooOldError(ConflictError):
    """A sample older than the edge's newest minus ``cache_duration`` (tf2 drops such
    data with a warning; framegraph refuses it)."""

    code = "stamp_too_old"


class LimitExceededError(FrameGraphError):
    """A configured limit (body size, rows, frames, edges, samples) was hit."""

    code = "payload_too_large"


class UnauthorizedError(FrameGraphError):
    """A request lacked the bearer token the service requires."""

    code = "unauthorized"


class ServiceUnavailableError(FrameGraphError, ConnectionError):
    """The client could not reach the service (connection refused, timeout)."""

    code = "unavailable"


class StoreError(FrameGraphError):
    """The durable store cannot be opened, read or written (names the file)."""

    code = "store_error"


class WriteConflictError(StoreError):
    """A shared store refused a write validated against an older version of the graph
    (another replica wrote first); the graph re-validates and retries it, and raises
    this only when it kept losing (try again)."""

    code = "write_conflict"


CONFLICT_RETRIES = 50  # how often a write is re-validated and retried before that error


class InvalidURDFError(InvalidInputError):
    """A robot description is not a URDF this library can use (names the element)."""

    code = "invalid_urdf"


class JointLimitError(InvalidInputError):
    """A joint position is outside the joint's limits (names the joint and the limits)."""

    code = "joint_limit"


class RobotNotFoundError(FrameGraphError, LookupError):
    """No robot of that name is in the graph."""

    code = "robot_not_found"


class JointNotFoundError(FrameGraphError, LookupError):
    """Joint names that no robot in the graph has (all of them are named)."""

    code = "joint_not_found"


class RobotConflictError(FrameGraphError):
    """A robot's name, frames or joint names are taken already."""

    code = "robot_conflict"


class UploadNotFoundError(FrameGraphError, LookupError):
    """No open upload of that id (never opened, committed, discarded or expired)."""

    code = "upload_not_found"


_BY_CODE: dict[str, type[FrameGraphError]] = {
    cls.code: cls
    for cls in (
        InvalidInputError,
        InvalidTransformError,
        FrameNotFoundError,
        EdgeNotFoundError,
        NoPathError,
        NotInvertibleError,
        ExtrapolationError,
        StaleTransformError,
        ConflictError,
        ParentConflictError,
        CycleError,
        EdgeKindConflictError,
        StampTooOldError,
        LimitExceededError,
        UnauthorizedError,
        ServiceUnavailableError,
        StoreError,
        WriteConflictError,
        InvalidURDFError,
        JointLimitError,
        RobotNotFoundError,
        JointNotFoundError,
        RobotConflictError,
        UploadNotFoundError,
    )
}


def _all_subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from _all_subclasses(sub)


def error_from_code(code: str, message: str, type: str | None = None,  # noqa: A002
                    **details: Any) -> FrameGraphError:
    """Rebuild the library exception for an API error ``code`` (and class name ``type``).

    Examples
    --------
    >>> err = error_from_code("no_path", "no path from 'a' to 'b'", target="a", source="b")
    >>> isinstance(err, NoPathError), err.details["target"]
    (True, 'a')
    >>> type(error_from_code("invalid_input", "bad name", type="InvalidFrameNameError"))
    <class 'framegraph.errors.InvalidFrameNameError'>
    """
    cls = _BY_CODE.get(code, FrameGraphError)
    if type is not None:
        sub = next((c for c in _all_subclasses(cls) if c.__name__ == type and c.code == code),
                   None)
        cls = sub or cls
    return cls(message, **details)
