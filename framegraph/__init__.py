"""framegraph: named frames, homogeneous transforms, exact lookups.

``T_a_b`` maps coordinates in frame ``b`` to frame ``a`` (the notes' ``^A_B T``), and
paths compose by post-multiplication: ``T_a_c = T_a_b @ T_b_c``. Quaternions are
``[x, y, z, w]`` (scalar last) unless ``scalar_first=True`` is passed. See
``docs/conventions.md``.
"""

from .errors import (
    ConflictError,
    CycleError,
    EdgeKindConflictError,
    EdgeNotFoundError,
    ExtrapolationError,
    FrameGraphError,
    FrameNotFoundError,
    InvalidFrameNameError,
    InvalidInputError,
    InvalidTransformError,
    LimitExceededError,
    NoPathError,
    NotInvertibleError,
    ParentConflictError,
    PointAtInfinityError,
    ServiceUnavailableError,
    StaleTransformError,
    StampTooOldError,
    UnauthorizedError,
)
from .homogeneous import from_homogeneous, to_homogeneous, transform_points_2d
from .quaternion import (
    Quaternion,
    axis_angle_from_quat,
    matrix_from_quat,
    quat_angle,
    quat_canonical,
    quat_conjugate,
    quat_dot,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_inverse,
    quat_is_unit,
    quat_multiply,
    quat_norm,
    quat_normalize,
    quat_power,
    quat_rotate,
    quat_slerp,
)
from .rotations import (
    GimbalLockWarning,
    axis_angle_from_matrix,
    check_rotation,
    euler_from_matrix,
    euler_from_quat,
    is_rotation,
    matrix_from_axis_angle,
    matrix_from_euler,
    matrix_from_rotvec,
    matrix_from_rpy,
    nearest_rotation,
    quat_from_euler,
    quat_from_rotvec,
    quat_from_rpy,
    rot2d,
    rot2d_homogeneous,
    rot_x,
    rot_y,
    rot_z,
    rotvec_from_matrix,
    rotvec_from_quat,
    rpy_from_matrix,
    rpy_from_quat,
    skew,
    translation2d,
)
from .transform import Transform, TransformKind

__version__ = "0.1.0"

__all__ = [
    # value types
    "Transform",
    "TransformKind",
    "Quaternion",
    # homogeneous coordinates
    "to_homogeneous",
    "from_homogeneous",
    "transform_points_2d",
    # rotation constructors
    "rot2d",
    "rot2d_homogeneous",
    "translation2d",
    "rot_x",
    "rot_y",
    "rot_z",
    "skew",
    # rotation conversions
    "matrix_from_rpy",
    "rpy_from_matrix",
    "matrix_from_euler",
    "euler_from_matrix",
    "matrix_from_axis_angle",
    "axis_angle_from_matrix",
    "matrix_from_rotvec",
    "rotvec_from_matrix",
    "matrix_from_quat",
    "quat_from_matrix",
    "quat_from_axis_angle",
    "axis_angle_from_quat",
    "quat_from_rotvec",
    "rotvec_from_quat",
    "quat_from_euler",
    "euler_from_quat",
    "quat_from_rpy",
    "rpy_from_quat",
    "check_rotation",
    "is_rotation",
    "nearest_rotation",
    "GimbalLockWarning",
    # quaternion batch functions
    "quat_multiply",
    "quat_conjugate",
    "quat_inverse",
    "quat_dot",
    "quat_norm",
    "quat_normalize",
    "quat_is_unit",
    "quat_rotate",
    "quat_power",
    "quat_slerp",
    "quat_canonical",
    "quat_angle",
    # errors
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
]

from .camera import PlaneHits, Projection, Rays  # noqa: E402
from .consistency import LoopReport  # noqa: E402
from .graph import FrameGraph  # noqa: E402
from .records import EdgeInfo, EdgeRole, FrameInfo, FrameKind, LookupResult  # noqa: E402

__all__ += [
    "FrameGraph",
    "FrameKind",
    "EdgeRole",
    "FrameInfo",
    "EdgeInfo",
    "LookupResult",
    "LoopReport",
    "Projection",
    "Rays",
    "PlaneHits",
    "speedups_enabled",
]

__all__ += ["Client", "AsyncClient"]


def speedups_enabled() -> bool:
    """Whether the optional C modules were built and import: ``framegraph._speedups``
    (the path evaluator, a history's sample append) and ``framegraph._ckernels``
    (``Transform.apply``'s one-pass loop, a robot's joint matrices).

    Without them (no C compiler at install time: ``pip install -v`` then prints a line
    ``WARNING: framegraph._speedups was not built``) framegraph runs the same math in
    Python and numpy, with the same results, more slowly.

    Examples
    --------
    >>> import framegraph
    >>> framegraph.speedups_enabled() in (True, False)
    True
    """
    try:
        from . import _ckernels, _speedups  # noqa: F401
    except ImportError:
        return False
    return True


def __getattr__(name: str):
    """``framegraph.Client`` / ``AsyncClient`` load httpx only when first used."""
    if name in ("Client", "AsyncClient"):
        from . import client

        return getattr(client, name)
    raise AttributeError(f"module 'framegraph' has no attribute {name!r}")
