"""Back-projecting a pixel of the table camera onto the table (the lab demo).

A pixel is a ray from the camera centre; ``POST /v1/backproject`` with a plane intersects
the ray with it. The table's top is the plane ``z = 0`` of frame ``table``, i.e.
``[n, d] = [0, 0, 1, 0]``: the answer is the point on the table that the pixel sees, in
any frame asked for.

Run: ``.venv/bin/python examples/lab_backproject_pixel.py``
"""

import numpy as np
from _lab import lab_service, show

from framegraph.client import Client

pixels = np.array([[400.0, 300.0], [320.0, 240.0]])
table_top = ("table", [0.0, 0.0, 1.0, 0.0])

with lab_service(__doc__.splitlines()[0]) as (url, token), Client(url, token=token) as c:
    show("pixels", pixels)
    hits = c.backproject("table_camera_image", pixels, "table", plane=table_top)
    show("on the table, in table", hits.points)
    print(f"both hit: {bool(np.all(hits.hit))}")
    in_world = c.backproject("table_camera_image", pixels, "world", plane=table_top)
    show("on the table, in world", in_world.points)
    rays = c.backproject("table_camera_image", pixels, "table")
    show("ray origins in table", rays.origins)
    show("ray directions in table", rays.directions)
