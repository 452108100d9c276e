"""The geometry and robot methods of :class:`~framegraph.graph.FrameGraph` (a mixin).

Each composes the facade's own lookups (``_lookup_held`` under the state lock) with the
value layer's operations (:class:`~framegraph.transform.Transform`'s ``apply``,
:mod:`framegraph.camera`), or delegates to :mod:`framegraph.robots`; none touches the
topology or the resolver. Kept apart so that the facade's class stays the core of writes
and lookups.
"""

from __future__ import annotations

from . import camera
from ._writes import parse_time
from .errors import InvalidInputError, NotInvertibleError
from .names import normalize_frame_name
from .records import FrameKind, LookupResult
from .stamps import to_ns

__all__ = ["GeometryMethods", "RobotMethods"]

_IMAGE = FrameKind.IMAGE


class GeometryMethods:
    """``lookup_at``, ``transform_*``, ``project`` and ``backproject``."""

    def lookup_at(self, target: str, target_time, source: str, source_time, fixed: str
                  ) -> LookupResult:
        """The source at ``source_time`` seen from the target at ``target_time``.

        Composes ``T_target_fixed(target_time) @ T_fixed_source(source_time)`` through a
        frame ``fixed`` that does not move over the interval (tf2's advanced lookup). The
        reported time is ``target_time``.
        """
        target, source = self._pair(target, source)
        fixed = normalize_frame_name(fixed, "fixed")
        tt, st = to_ns(target_time, "target_time"), to_ns(source_time, "source_time")
        with self._lock:  # both halves from one state of the graph (no write between)
            for name, field in ((target, "target"), (source, "source"), (fixed, "fixed")):
                self._require_frame(name, field)
            a = self._lookup_held(target, fixed, tt)
            b = self._lookup_held(fixed, source, st)
        if b.transform.is_projection:
            raise NotInvertibleError(f"fixed frame {fixed!r} is reached from the source only "
                                     "through a projection", frame=fixed)
        return LookupResult(a.transform @ b.transform, a.target, b.source,
                            a.path + b.path[1:], tt)

    def transform_points(self, target: str, source: str, points, time=None, *, path=None):
        """Points ``(N, 3)`` (or homogeneous ``(N, 4)``) of ``source`` expressed in ``target``."""
        return self.lookup(target, source, time, path=path).transform.apply(points)

    def transform_homogeneous(self, target: str, source: str, points, time=None, *, path=None):
        """Homogeneous points ``(N, 4)``; rows with ``h = 0`` are directions."""
        from ._validation import as_batch

        p, single = as_batch(points, "points", 4)
        out = self.lookup(target, source, time, path=path).transform._apply(p)
        return out[0] if single else out

    def transform_vectors(self, target: str, source: str, vectors, time=None, *, path=None):
        """Direction vectors ``(N, 3)``: rotated (linear part), never translated."""
        return self.lookup(target, source, time, path=path).transform.apply_vectors(vectors)

    def transform_planes(self, target: str, source: str, planes, time=None, *, path=None):
        """Planes ``[nx, ny, nz, d]`` (``n . x + d = 0``) of ``source`` in ``target``."""
        return self.lookup(target, source, time, path=path).transform.apply_planes(planes)

    def project(self, image: str, source: str, points, time=None, *, path=None):
        """Pixels and depth of points of ``source`` in the image frame ``image``.

        Returns a :class:`~framegraph.camera.Projection`: ``pixels (N, 2)`` (NaN where
        not in front), ``depth (N,)`` and ``in_front (N,)``.
        """
        source = normalize_frame_name(source, "source")
        t = parse_time(time, None)
        with self._lock:
            res = self._image_lookup(image, source, "source", t, path)
        return camera.project(res.transform, points, res.time)

    def backproject(self, image: str, pixels, target: str, plane=None, time=None, *,
                    path=None):
        """Rays (or plane hits) in ``target`` of pixels of ``image``.

        Without ``plane``: :class:`~framegraph.camera.Rays` with the camera centre and
        unit directions in ``target``. With ``plane = (frame, [nx, ny, nz, d])``:
        :class:`~framegraph.camera.PlaneHits` with the intersection points in ``target``
        and ``hit`` False where the ray is parallel to the plane or meets it behind the
        camera (those points are NaN).
        """
        target = normalize_frame_name(target, "target")
        t = parse_time(time, None)
        if plane is not None:
            if not isinstance(plane, (tuple, list)) or len(plane) != 2:
                raise InvalidInputError("plane must be (frame, [nx, ny, nz, d])",
                                        field="plane")
            frame, coeffs = plane
            frame = normalize_frame_name(frame, "plane.frame")
        with self._lock:  # the camera and the plane from one state of the graph
            res = self._image_lookup(image, target, "target", t, path)
            if plane is not None:
                self._require_frame(frame, "plane.frame")
                plane_t = self._lookup_held(target, frame, res.time_ns if t is None else t)
        if plane is None:
            return camera.backproject(res.transform, pixels, res.time)
        plane_in_target = plane_t.transform.apply_planes(coeffs)
        return camera.intersect(res.transform, pixels, plane_in_target, res.time)

    def _image_lookup(self, image: str, other: str, other_field: str, t, path=None
                      ) -> LookupResult:
        """``P_image_other`` for project / backproject (``other`` normalized, ``t`` in ns;
        the caller holds the lock)."""
        image = normalize_frame_name(image, "image")
        self._require_frame(image, "image")
        if self._topo.frames[image].kind is not _IMAGE:
            raise InvalidInputError(f"frame {image!r} is a spatial frame; project and "
                                    "backproject need an image frame", frame=image,
                                    field="image")
        self._require_frame(other, other_field)
        res = self._lookup_held(image, other, t, path)
        if not res.transform.is_projection:
            raise InvalidInputError(f"the path from {other!r} to image {image!r} has no "
                                    "projection", frame=image, field="image")
        return res


class RobotMethods:
    """The robot methods; :mod:`framegraph.robots` keeps the models."""

    def add_robot(self, urdf_text_or_path, name=None, prefix="", parent=None, transform=None,
                  initial=None, **kwargs):
        """:func:`framegraph.robots.add_robot` on this graph (a robot from a URDF)."""
        from .robots import add_robot

        return add_robot(self, urdf_text_or_path, name, prefix, parent, transform, initial,
                         **kwargs)

    def set_joint_positions(self, robot, positions, stamp=None) -> None:
        """:func:`framegraph.robots.set_joint_positions` on this graph."""
        from .robots import set_joint_positions

        set_joint_positions(self, robot, positions, stamp)

    def robots(self) -> list:
        """:func:`framegraph.robots.robots`: every robot of this graph."""
        from .robots import robots

        return robots(self)

    def robot(self, name: str):
        """:func:`framegraph.robots.robot`: one robot of this graph."""
        from .robots import robot

        return robot(self, name)

    def remove_robot(self, name: str) -> None:
        """:func:`framegraph.robots.remove_robot`: its frames and edges go."""
        from .robots import remove_robot

        remove_robot(self, name)
