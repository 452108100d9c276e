"""The public API is a decision: this is the list we meant, and every name resolves."""

import framegraph

EXPECTED = {
    # value types and the graph
    "Transform", "TransformKind", "Quaternion", "FrameGraph", "FrameKind", "FrameInfo",
    "EdgeInfo", "EdgeRole", "LookupResult", "LoopReport", "Projection", "Rays", "PlaneHits",
    "Client", "AsyncClient", "speedups_enabled",
    # homogeneous coordinates
    "to_homogeneous", "from_homogeneous", "transform_points_2d",
    # rotation constructors and conversions
    "rot2d", "rot2d_homogeneous", "translation2d", "rot_x", "rot_y", "rot_z", "skew",
    "matrix_from_rpy", "rpy_from_matrix", "matrix_from_euler", "euler_from_matrix",
    "matrix_from_axis_angle", "axis_angle_from_matrix", "matrix_from_rotvec",
    "rotvec_from_matrix", "matrix_from_quat", "quat_from_matrix", "quat_from_axis_angle",
    "axis_angle_from_quat", "quat_from_rotvec", "rotvec_from_quat", "quat_from_euler",
    "euler_from_quat", "quat_from_rpy", "rpy_from_quat", "check_rotation", "is_rotation",
    "nearest_rotation",
    "GimbalLockWarning",
    # quaternion batch functions
    "quat_multiply", "quat_conjugate", "quat_inverse", "quat_dot", "quat_norm",
    "quat_normalize", "quat_is_unit", "quat_rotate", "quat_power", "quat_slerp",
    "quat_canonical", "quat_angle",
    # errors
    "FrameGraphError", "InvalidInputError", "InvalidTransformError", "InvalidFrameNameError",
    "PointAtInfinityError", "FrameNotFoundError", "EdgeNotFoundError", "NoPathError",
    "NotInvertibleError", "ExtrapolationError", "StaleTransformError", "LimitExceededError",
    "UnauthorizedError", "ServiceUnavailableError", "ConflictError", "ParentConflictError",
    "CycleError", "EdgeKindConflictError", "StampTooOldError",
}


def test_exported_names_are_the_ones_we_meant():
    assert set(framegraph.__all__) == EXPECTED
    assert len(framegraph.__all__) == len(set(framegraph.__all__)), "duplicate in __all__"


def test_every_exported_name_resolves():
    for name in framegraph.__all__:
        assert getattr(framegraph, name) is not None, name


def test_errors_share_one_base_and_keep_builtin_bases():
    for name in EXPECTED:
        obj = getattr(framegraph, name)
        if isinstance(obj, type) and name.endswith("Error"):
            assert issubclass(obj, framegraph.FrameGraphError), name
    assert issubclass(framegraph.InvalidTransformError, ValueError)
    assert issubclass(framegraph.FrameNotFoundError, LookupError)
    assert issubclass(framegraph.ServiceUnavailableError, ConnectionError)


def test_speedups_enabled_says_whether_the_c_module_imports():
    try:
        import framegraph._ckernels  # noqa: F401
        import framegraph._speedups  # noqa: F401
    except ImportError:
        built = False
    else:
        built = True
    assert framegraph.speedups_enabled() is built
