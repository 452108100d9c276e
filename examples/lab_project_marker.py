"""Projecting the table's marker into the table camera's image (the lab demo).

The marker is a 4 cm square on the table (frame ``marker``); the table camera stands at
the table's edge, looking at the table's origin; its image frame ``table_camera_image``
holds the intrinsics ``K`` as ``image -> camera`` projection edge. ``POST /v1/project``
composes ``K [R | t]`` from the graph and answers pixels, depth and whether each point is
in front of the camera.

Run: ``.venv/bin/python examples/lab_project_marker.py``
"""

import numpy as np
from _lab import lab_service, show

from framegraph.client import Client

HALF = 0.02
corners = np.array([[-HALF, -HALF, 0.0], [HALF, -HALF, 0.0], [HALF, HALF, 0.0],
                    [-HALF, HALF, 0.0], [0.0, 0.0, 0.0]])

with lab_service(__doc__.splitlines()[0]) as (url, token), Client(url, token=token) as c:
    show("marker corners in marker", corners)
    p = c.project("table_camera_image", "marker", corners)
    show("pixels", p.pixels)
    show("depth", p.depth)
    print(f"all in front: {bool(np.all(p.in_front))}")
    T = c.lookup("table_camera", "marker").transform
    show("marker centre in table_camera", T.apply(np.zeros(3)))
