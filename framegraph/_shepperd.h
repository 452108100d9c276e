/* framegraph/_shepperd.h: a rotation matrix's unit quaternion, for the C modules.
 *
 * Included by _speedups.c (a rigid sample's rotation) and _joint_pose.h (a joint's). */
#ifndef FRAMEGRAPH_SHEPPERD_H
#define FRAMEGRAPH_SHEPPERD_H

#include <math.h>

/* The unit quaternion (x, y, z, w), w >= 0, of the rotation of a row-major 4x4 matrix m:
 * Shepperd's method, the same operations in the same order as quaternion._quat_from_rows
 * (scale 1). The one C copy of the formula. */
static inline void shepperd(const double *m, double *q)
{
    double a = m[0], b = m[1], c = m[2], d = m[4], e = m[5], f = m[6];
    double g = m[8], h = m[9], i = m[10];
    double tr = a + e + i, x, y, z, w;
    if (tr >= a && tr >= e && tr >= i) {
        double w4 = 2.0 * sqrt(1.0 + tr);
        x = (h - f) / w4; y = (c - g) / w4; z = (d - b) / w4; w = 0.25 * w4;
    }
    else if (a >= e && a >= i) {
        double x4 = 2.0 * sqrt(1.0 + a - e - i);
        x = 0.25 * x4; y = (b + d) / x4; z = (c + g) / x4; w = (h - f) / x4;
    }
    else if (e >= i) {
        double y4 = 2.0 * sqrt(1.0 - a + e - i);
        x = (b + d) / y4; y = 0.25 * y4; z = (f + h) / y4; w = (c - g) / y4;
    }
    else {
        double z4 = 2.0 * sqrt(1.0 - a - e + i);
        x = (c + g) / z4; y = (f + h) / z4; z = 0.25 * z4; w = (d - b) / z4;
    }
    double n = sqrt(x * x + y * y + z * z + w * w);
    if (w < 0)
        n = -n;
    q[0] = x / n; q[1] = y / n; q[2] = z / n; q[3] = w / n;
}

#endif
