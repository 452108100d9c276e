"""Checking a calibration loop (the lab demo).

The table camera is calibrated twice: against the table (``table -> table_camera``, in the
tree) and, by an eye-to-hand calibration, against the arm's base (``arm_base ->
table_camera``, a redundant edge). With ``world -> table`` and ``world -> arm_base`` the
two close a loop; composed around it they should give the identity. ``GET
/v1/consistency`` reports each loop's residual: what ``framegraph check`` prints.

Run: ``.venv/bin/python examples/lab_check_calibration.py``
"""

from _lab import lab_service

from framegraph.client import Client

MAX_MM, MAX_DEG = 1.0, 0.1

with lab_service(__doc__.splitlines()[0]) as (url, token), Client(url, token=token) as c:
    loops = c.check_consistency()
    print(f"loops = {len(loops)}")
    for r in loops:
        print(f"loop: {' -> '.join(r.frames + (r.frames[0],))}")
        print(f"translation error mm = {r.translation_error * 1000:.6f}")
        print(f"rotation error deg = {r.rotation_error_deg:.6f}")
        ok = r.translation_error * 1000 <= MAX_MM and r.rotation_error_deg <= MAX_DEG
        print(f"within {MAX_MM:g} mm and {MAX_DEG:g} deg: {ok}")
