"""The geometry methods of :class:`~framegraph.client.Client` and ``AsyncClient``.

``transform_points``, ``transform_homogeneous``, ``transform_vectors``,
``transform_planes``, ``project`` and ``backproject``, with the same arguments and results
as :class:`~framegraph.graph.FrameGraph`'s. Arrays travel as JSON rows, or as .npy both
ways above the client's ``npy_threshold`` rows. Each builds a :class:`_Request` that the
sync or async executor sends (``self._send``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._requests import (
    _JSON,
    NPY,
    _header_time,
    _json,
    _json_body,
    _names,
    _npy,
    _npy_bytes,
    _opt_float,
    _params,
    _Request,
    _rows,
)
from ._validation import as_batch
from .camera import PlaneHits, Projection, Rays
from .errors import InvalidInputError

__all__ = ["GeometryOperations", "GEOMETRY_OPERATIONS"]

GEOMETRY_OPERATIONS = ["transform_points", "transform_homogeneous", "transform_vectors",
                       "transform_planes", "project", "backproject"]


class GeometryOperations:
    """Points, vectors, planes and pixels mapped by the service."""

    npy_threshold: int

    def _send(self, req: _Request) -> Any:  # pragma: no cover - provided by the executors
        raise NotImplementedError

    # -- array bodies --------------------------------------------------------------------
    def _array_request(self, path: str, field: str, arr: np.ndarray, names: dict[str, Any],
                       time, parse_json, parse_npy) -> _Request:
        """JSON, or .npy (names in the query) when ``arr`` has more than the threshold rows."""
        if len(arr) > self.npy_threshold:
            return _Request("POST", path, parse_npy, params=_params(**names, time=time),
                            body=_npy_bytes(arr), content_type=NPY, accept=NPY)
        body = {**names, field: arr.tolist(), "time": time}
        return _Request("POST", path, parse_json, body=_json_body(body), content_type=_JSON)

    def _mapping(self, path, field, target, source, values, time, widths, out_field,
                 names=("target", "source")):
        target, source = _names((target, names[0]), (source, names[1]))
        arr, single = as_batch(values, field, widths)
        time = _opt_float(time, "time")
        width = arr.shape[1]

        def finish(out: np.ndarray):
            return out[0] if single else out

        return self._send(self._array_request(
            path, field, arr, dict(zip(names, (target, source), strict=True)), time,
            lambda r: finish(_rows(_json(r)[out_field], width)),
            lambda r: finish(_npy(r))))

    # -- geometry ------------------------------------------------------------------------
    def transform_points(self, target: str, source: str, points, time: float | None = None
                         ) -> np.ndarray:
        """Points ``(N, 3)`` (or homogeneous ``(N, 4)``) of ``source`` in ``target``.

        Examples
        --------
        >>> c.transform_points("world", "camera", [[1.0, 0.0, 0.0]])   # doctest: +SKIP
        array([[1., 1., 0.]])
        """
        return self._mapping("/points", "points", target, source, points, time, (3, 4),
                             "points")

    def transform_homogeneous(self, target: str, source: str, points,
                              time: float | None = None) -> np.ndarray:
        """Homogeneous points ``(N, 4)``; rows with ``h = 0`` are directions."""
        return self._mapping("/points", "points", target, source, points, time, 4, "points")

    def transform_vectors(self, target: str, source: str, vectors, time: float | None = None
                          ) -> np.ndarray:
        """Direction vectors ``(N, 3)``: rotated (linear part), never translated."""
        return self._mapping("/vectors", "vectors", target, source, vectors, time, 3,
                             "vectors")

    def transform_planes(self, target: str, source: str, planes, time: float | None = None
                         ) -> np.ndarray:
        """Planes ``[nx, ny, nz, d]`` (``n . x + d = 0``) of ``source`` in ``target``."""
        return self._mapping("/planes", "planes", target, source, planes, time, 4, "planes")

    def project(self, image: str, source: str, points, time: float | None = None
                ) -> Projection:
        """Pixels and depth of points of ``source`` in the image frame ``image``.

        Examples
        --------
        >>> p = c.project("image", "table", [[0.0, 0.0, 0.0]])   # doctest: +SKIP
        >>> p.pixels, p.in_front                                  # doctest: +SKIP
        (array([[320., 240.]]), array([ True]))
        """
        image, source = _names((image, "image"), (source, "source"))
        arr, _ = as_batch(points, "points", 3)
        time = _opt_float(time, "time")

        def from_json(r):
            d = _json(r)
            return Projection(_rows(d["pixels"], 2), np.array(d["depth"], dtype=np.float64),
                              np.array(d["in_front"], dtype=bool).reshape(-1), d["time"])

        def from_npy(r):
            a = _npy(r)
            return Projection(np.ascontiguousarray(a[:, :2]), np.ascontiguousarray(a[:, 2]),
                              a[:, 3] != 0, _header_time(r))

        return self._send(self._array_request("/project", "points", arr,
                                              {"image": image, "source": source}, time,
                                              from_json, from_npy))

    def backproject(self, image: str, pixels, target: str, plane=None,
                    time: float | None = None) -> Rays | PlaneHits:
        """Rays (or, with ``plane = (frame, [nx, ny, nz, d])``, plane hits) in ``target``.

        Without a plane, large pixel arrays travel as .npy both ways; with a plane the
        request is JSON (the plane has no query form) and a large answer comes back as .npy.

        Examples
        --------
        >>> hits = c.backproject("image", [[320, 240]], "table", ("table", [0, 0, 1, 0]))
        ... # doctest: +SKIP
        >>> hits.points.round(12), hits.hit                       # doctest: +SKIP
        (array([[0., 0., 0.]]), array([ True]))
        """
        image, target = _names((image, "image"), (target, "target"))
        arr, _ = as_batch(pixels, "pixels", 2)
        time = _opt_float(time, "time")
        names = {"image": image, "target": target}
        if plane is None:
            def rays_json(r):
                d = _json(r)
                return Rays(_rows(d["origins"], 3), _rows(d["directions"], 3), d["time"])

            def rays_npy(r):
                a = _npy(r)
                return Rays(np.ascontiguousarray(a[:, :3]), np.ascontiguousarray(a[:, 3:]),
                            _header_time(r))

            return self._send(self._array_request("/backproject", "pixels", arr, names, time,
                                                  rays_json, rays_npy))
        if not isinstance(plane, (tuple, list)) or len(plane) != 2:
            raise InvalidInputError("plane must be (frame, [nx, ny, nz, d])", field="plane")
        frame, coeffs = plane
        (frame,) = _names((frame, "plane.frame"))
        coeffs = np.asarray(coeffs, dtype=np.float64).reshape(-1).tolist()
        big = len(arr) > self.npy_threshold

        def hits(r):
            if big:
                a = _npy(r)
                return PlaneHits(np.ascontiguousarray(a[:, :3]), a[:, 3] != 0, _header_time(r))
            d = _json(r)
            return PlaneHits(_rows(d["points"], 3), np.array(d["hit"], dtype=bool).reshape(-1),
                             d["time"])

        body = {**names, "pixels": arr.tolist(), "plane": {"frame": frame, "plane": coeffs},
                "time": time}
        return self._send(_Request("POST", "/backproject", hits, body=_json_body(body),
                                   content_type=_JSON, accept=NPY if big else _JSON))
