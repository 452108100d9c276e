"""FrameGraph.project / backproject against an independent pinhole computation in numpy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from framegraph import (
    FrameGraph,
    FrameNotFoundError,
    InvalidFrameNameError,
    InvalidInputError,
    NoPathError,
    NotInvertibleError,
    ParentConflictError,
    Transform,
)

FX, FY, CX, CY = 600.0, 580.0, 320.0, 240.0
K = np.array([[FX, 0.0, CX], [0.0, FY, CY], [0.0, 0.0, 1.0]])


def rigid(rotvec=(0.0, 0.0, 0.0), t=(0.0, 0.0, 0.0)) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    m[:3, 3] = t
    return m


def close(a, b, atol=1e-9):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=atol, rtol=0)


# world -> robot -> cam (rigid), cam_image -> cam (the projection K [I | 0])
T_WR = rigid([0.0, 0.0, 0.4], [2.0, 1.0, 0.0])
T_RC = rigid([-np.pi / 2 - 0.5, 0.05, -0.2], [0.1, 0.0, 1.2])
T_WC = T_WR @ T_RC
T_WTABLE = rigid([0.05, -0.03, 0.7], [2.5, 1.5, 0.1])


@pytest.fixture
def g():
    graph = FrameGraph()
    graph.set_transform("world", "robot", T_WR)
    graph.set_transform("robot", "cam", T_RC)
    graph.set_transform("cam_image", "cam", Transform.from_intrinsics(FX, FY, CX, CY))
    graph.set_transform("world", "table", T_WTABLE)
    return graph


def pinhole(points_world):
    """Pixels and depth of world points, by hand."""
    p = np.atleast_2d(points_world)
    cam = (np.linalg.inv(T_WC) @ np.c_[p, np.ones(len(p))].T).T[:, :3]
    uvs = cam @ K.T
    return uvs[:, :2] / uvs[:, 2:3], uvs[:, 2]


def points_in_front(n=25, seed=0):
    """World points at depth 0.5 to 8 m in front of the camera."""
    rng = np.random.default_rng(seed)
    cam = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(0.5, 8.0, n)]
    return (T_WC @ np.c_[cam, np.ones(n)].T).T[:, :3]


def test_lookup_into_the_image_is_the_full_projection(g):
    P = np.c_[K, np.zeros(3)] @ np.linalg.inv(T_WC)
    res = g.lookup("cam_image", "world")
    close(res.matrix, P)
    assert res.transform.is_projection
    assert res.path == ("cam_image", "cam", "robot", "world")


def test_project_matches_a_hand_pinhole(g):
    pts = points_in_front()
    proj = g.project("cam_image", "world", pts)
    pix, depth = pinhole(pts)
    close(proj.pixels, pix, atol=1e-7)
    close(proj.depth, depth)
    assert proj.in_front.all() and proj.time is None
    # from another frame the same points give the same pixels
    in_table = (np.linalg.inv(T_WTABLE) @ np.c_[pts, np.ones(len(pts))].T).T[:, :3]
    close(g.project("cam_image", "table", in_table).pixels, pix, atol=1e-7)


def test_points_behind_the_camera_are_flagged(g):
    cam = np.array([[0.1, 0.2, 2.0], [0.3, -0.1, -1.5], [0.0, 0.0, -0.01], [1.0, 1.0, 4.0]])
    pts = (T_WC @ np.c_[cam, np.ones(4)].T).T[:, :3]
    proj = g.project("cam_image", "world", pts)
    assert proj.in_front.tolist() == [True, False, False, True]
    assert np.isnan(proj.pixels[[1, 2]]).all()
    assert np.isfinite(proj.pixels[[0, 3]]).all()
    close(proj.depth, cam[:, 2])
    pix, _ = pinhole(pts[[0, 3]])
    close(proj.pixels[[0, 3]], pix, atol=1e-7)


def test_project_needs_an_image_frame(g):
    with pytest.raises(InvalidInputError) as ei:
        g.project("cam", "world", [[0.0, 0.0, 1.0]])
    assert "'cam'" in str(ei.value)


@pytest.fixture
def pixels():
    rng = np.random.default_rng(1)
    return np.c_[rng.uniform(0, 640, 12), rng.uniform(0, 480, 12)]


def test_backprojected_rays_start_at_the_centre_and_return_to_the_pixel(g, pixels):
    rays = g.backproject("cam_image", pixels, "world")
    close(rays.origins, np.broadcast_to(T_WC[:3, 3], (len(pixels), 3)))
    close(np.linalg.norm(rays.directions, axis=1), np.ones(len(pixels)), atol=1e-12)
    # the direction is K^-1 [u, v, 1] rotated into the world, up to a positive factor
    d_cam = np.c_[pixels, np.ones(len(pixels))] @ np.linalg.inv(K).T
    d_world = d_cam @ T_WC[:3, :3].T
    d_world /= np.linalg.norm(d_world, axis=1)[:, None]
    close(rays.directions, d_world)
    for k in (0.1, 1.0, 7.5):
        pts = rays.origins + k * rays.directions
        pix, depth = pinhole(pts)
        close(pix, pixels, atol=1e-6)
        assert (depth > 0).all()
        close(g.project("cam_image", "world", pts).pixels, pixels, atol=1e-6)


def test_rays_in_the_camera_frame(g, pixels):
    rays = g.backproject("cam_image", pixels, "cam")
    close(rays.origins, np.zeros((len(pixels), 3)))
    d = np.c_[(pixels[:, 0] - CX) / FX, (pixels[:, 1] - CY) / FY, np.ones(len(pixels))]
    close(rays.directions, d / np.linalg.norm(d, axis=1)[:, None])


def test_plane_hits_lie_on_the_plane_and_project_back(g, pixels):
    # the table top z = 0.02 in the table frame, expressed as n.x + d = 0 with a non-unit n
    plane_table = np.array([0.0, 0.0, 2.0, -0.04])
    # only keep pixels whose rays go down to the table (the camera looks down and ahead)
    hits = g.backproject("cam_image", pixels, "world", plane=("table", plane_table))
    assert hits.hit.any()
    p = hits.points[hits.hit]
    in_table = (np.linalg.inv(T_WTABLE) @ np.c_[p, np.ones(len(p))].T).T[:, :3]
    close(in_table[:, 2], np.full(len(p), 0.02))
    pix, depth = pinhole(p)
    close(pix, pixels[hits.hit], atol=1e-6)
    assert (depth > 0).all()
    assert np.isnan(hits.points[~hits.hit]).all()
    # the hits in the robot frame are the same points
    h2 = g.backproject("cam_image", pixels, "robot", plane=("table", plane_table))
    assert (h2.hit == hits.hit).all()
    close((T_WR @ np.c_[h2.points[h2.hit], np.ones(len(p))].T).T[:, :3], p, atol=1e-9)


def test_a_ray_parallel_to_the_plane_or_a_plane_behind_misses(g):
    centre = np.array([[CX, CY]])  # the optical axis, +z of the camera
    # the plane x = 1 of the camera frame is parallel to the axis
    side = g.backproject("cam_image", centre, "world", plane=("cam", [1.0, 0.0, 0.0, -1.0]))
    assert side.hit.tolist() == [False] and np.isnan(side.points).all()
    # the plane z = -2 of the camera frame is behind it
    behind = g.backproject("cam_image", centre, "cam", plane=("cam", [0.0, 0.0, 1.0, 2.0]))
    assert behind.hit.tolist() == [False] and np.isnan(behind.points).all()
    # and z = +2 is in front, straight ahead
    ahead = g.backproject("cam_image", centre, "cam", plane=("cam", [0.0, 0.0, 1.0, -2.0]))
    assert ahead.hit.tolist() == [True]
    close(ahead.points, [[0.0, 0.0, 2.0]])


def test_a_general_projection_edge():
    """``P = K [R | t]`` straight from an image to the world: centre ``-A^-1 b``."""
    R = Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
    t = np.array([0.5, -0.2, 3.0])
    P = K @ np.c_[R, t]
    g = FrameGraph()
    g.set_transform("img", "world", P)
    g.set_transform("world", "obj", rigid([0, 0, 1.0], [0.2, 0.1, 0.0]))
    pts_obj = np.array([[0.1, 0.2, 0.3], [-0.5, 0.4, 1.0]])
    pts_world = (rigid([0, 0, 1.0], [0.2, 0.1, 0.0]) @ np.c_[pts_obj, np.ones(2)].T).T[:, :3]
    uvs = pts_world @ P[:, :3].T + P[:, 3]
    proj = g.project("img", "obj", pts_obj)
    close(proj.pixels, uvs[:, :2] / uvs[:, 2:3], atol=1e-7)
    close(proj.depth, uvs[:, 2])
    rays = g.backproject("img", proj.pixels, "world")
    centre = -np.linalg.solve(P[:, :3], P[:, 3])
    close(rays.origins[0], centre)
    # each ray passes through its world point
    v = pts_world - centre
    v /= np.linalg.norm(v, axis=1)[:, None]
    close(rays.directions, v, atol=1e-9)


def test_a_singular_projection_has_no_rays():
    P = np.zeros((3, 4))
    P[0, 0] = P[1, 1] = 1.0
    P[2, 3] = 1.0  # orthographic: A is singular
    g = FrameGraph()
    g.set_transform("img", "world", P)
    proj = g.project("img", "world", [[1.0, 2.0, 3.0]])
    close(proj.pixels, [[1.0, 2.0]])
    with pytest.raises(NotInvertibleError):
        g.backproject("img", [[1.0, 2.0]], "world")


def test_a_dynamic_projection_interpolates_element_wise():
    """A zooming camera: intrinsics samples at two stamps, pixels at a time between."""
    K1 = np.c_[K, np.zeros(3)]
    K2 = K1.copy()
    K2[0, 0], K2[1, 1] = 2 * FX, 2 * FY
    g = FrameGraph()
    g.set_transform("world", "cam", rigid(t=[0, 0, -1]))
    g.set_transform("img", "cam", K1, 0.0)
    g.set_transform("img", "cam", K2, 2.0)
    pts = np.array([[0.2, -0.1, 1.0], [0.5, 0.5, 3.0]])
    proj = g.project("img", "world", pts, time=0.5)
    Km = 0.75 * K1 + 0.25 * K2
    uvs = (pts + [0, 0, 1]) @ Km[:, :3].T
    close(proj.pixels, uvs[:, :2] / uvs[:, 2:3], atol=1e-7)
    assert proj.time == 0.5
    assert g.project("img", "world", pts).time == 2.0


def K_matrix(fx=500.0, fy=520.0, cx=320.0, cy=240.0) -> np.ndarray:
    P = np.zeros((3, 4))
    P[:, :3] = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    return P


# --------------------------------------------------------------------------- 5. backproject
@pytest.fixture
def camera_graph():
    g = FrameGraph()
    g.set_transform("world", "robot", rigid([0, 0, 0.4], [2, 1, 0]))
    g.set_transform("robot", "cam", rigid([np.pi, 0, 0], [0.1, 0, 1.2]))  # looking down
    g.set_transform("cam_image", "cam", K_matrix())
    return g


def test_backproject_onto_a_plane_of_an_unknown_frame_names_the_plane(camera_graph):
    with pytest.raises(FrameNotFoundError) as ei:
        camera_graph.backproject("cam_image", [[320.0, 240.0]], "world",
                                 plane=("florr", [0, 0, 1, 0]))
    d = ei.value.details
    assert (d["field"], d["frame"]) == ("plane.frame", "florr")
    assert "'florr'" in str(ei.value)
    with pytest.raises(InvalidFrameNameError) as ei:
        camera_graph.backproject("cam_image", [[320.0, 240.0]], "world",
                                 plane=("a b", [0, 0, 1, 0]))
    assert ei.value.details["field"] == "plane.frame"


def test_backproject_into_an_unknown_target_names_the_target(camera_graph):
    for plane in (None, ("world", [0, 0, 1, 0])):
        with pytest.raises(FrameNotFoundError) as ei:
            camera_graph.backproject("cam_image", [[320.0, 240.0]], "wrld", plane=plane)
        assert (ei.value.details["field"], ei.value.details["frame"]) == ("target", "wrld")
    with pytest.raises(FrameNotFoundError) as ei:
        camera_graph.project("cam_image", "wrld", [[0.0, 0.0, 1.0]])
    assert ei.value.details["field"] == "source"
    with pytest.raises(FrameNotFoundError) as ei:
        camera_graph.backproject("cam_imag", [[320.0, 240.0]], "world")
    assert ei.value.details["field"] == "image"


def test_backproject_onto_a_known_plane_still_hits_it(camera_graph):
    hits = camera_graph.backproject("cam_image", [[320.0, 240.0]], "world",
                                    plane=("world", [0, 0, 1, 0]))
    assert hits.hit.all()
    close(hits.points[:, 2], [0.0])




def test_images_reach_their_camera_through_the_tree_and_never_go_backwards():
    g = FrameGraph()
    for i in range(1, 60):
        g.set_transform(f"f{(i - 1) // 2}", f"f{i}", rigid(t=[0.1 * i, 0, 0]))
    g.set_transform("f10_image", "f10", K_matrix())
    g.set_transform("f11_image", "f11", K_matrix())
    assert g.frame("f10").parent == "f4"  # the image frame is not the camera's parent
    assert g.lookup("f10_image", "f41").path == ("f10_image", "f10", "f4", "f9", "f20",
                                                  "f41")
    with pytest.raises(NotInvertibleError, match="f10_image -> f10 .projection."):
        g.lookup("f41", "f10_image")  # into the camera from its pixels: no inverse
    with pytest.raises(NotInvertibleError, match="f11_image -> f11 .projection."):
        g.lookup("f10_image", "f11_image")  # pixels of one camera from another's


def test_no_path_errors_name_the_image_and_both_roots():
    g = FrameGraph()
    g.set_transform("robot", "camA", rigid(t=[1, 0, 0]))
    g.set_transform("stereo", "camA", K_matrix())
    with pytest.raises(ParentConflictError, match="one camera"):  # an image: one camera
        g.set_transform("stereo", "camB", K_matrix())
    g.set_transform("dock", "charger", rigid(t=[0, 0, 1]))
    g.set_transform("imgC", "charger", K_matrix())
    with pytest.raises(NoPathError, match="'imgC' to 'robot': they are in separate trees") as ei:
        g.lookup("imgC", "robot")  # the image of one camera: the error names the image
    assert ei.value.details["target"] == "imgC"
    assert ei.value.details["target_roots"] == ["dock"]
    assert ei.value.details["source_roots"] == ["robot"]
