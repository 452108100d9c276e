/* framegraph/_joint_pose.h: one moving joint's pose and its Sample._parts, for the C
 * modules.
 *
 * Included by _ckernels.c (joint_poses: every joint of an arm) and _robot.c (a joint
 * state written in one call). The one C copy of framegraph._kinematics.JointKernel's
 * formula T(q) = P + cos q U + sin q V + q W. */
#ifndef FRAMEGRAPH_JOINT_POSE_H
#define FRAMEGRAPH_JOINT_POSE_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "_shepperd.h"

/* The matrix m (row-major 4x4) of a joint at position x from its basis b (the 64 doubles
 * P, U, V, W of the joint, each row-major 4x4), and its unit quaternion qq (shepperd):
 * m = ((P + cos x U) + sin x V) + x W element by element, in that order. */
static inline void joint_pose(const double *b, double x, double *m, double *qq)
{
    double c = cos(x), s = sin(x);
    for (int j = 0; j < 16; j++)
        m[j] = ((b[j] + c * b[16 + j]) + s * b[32 + j]) + x * b[48 + j];
    shepperd(m, qq);
}

/* ((x, y, z, w), (tx, ty, tz), 1.0) of a quaternion and a 4x4 matrix's translation, the
 * layout of Sample._parts, built directly (Py_BuildValue parses its format on every
 * call: ~10x the cost). A new reference, or NULL with an exception set. */
static inline PyObject *parts_tuple(const double *q, const double *m)
{
    PyObject *pq = PyTuple_New(4), *pt = PyTuple_New(3), *out = PyTuple_New(3);
    PyObject *one = PyFloat_FromDouble(1.0);
    if (pq == NULL || pt == NULL || out == NULL || one == NULL)
        goto fail;
    for (int i = 0; i < 4; i++) {
        PyObject *f = PyFloat_FromDouble(q[i]);
        if (f == NULL)
            goto fail;
        PyTuple_SET_ITEM(pq, i, f);
    }
    for (int i = 0; i < 3; i++) {
        PyObject *f = PyFloat_FromDouble(m[4 * i + 3]);
        if (f == NULL)
            goto fail;
        PyTuple_SET_ITEM(pt, i, f);
    }
    PyTuple_SET_ITEM(out, 0, pq);
    PyTuple_SET_ITEM(out, 1, pt);
    PyTuple_SET_ITEM(out, 2, one);
    return out;
fail:
    Py_XDECREF(pq);
    Py_XDECREF(pt);
    Py_XDECREF(out);
    Py_XDECREF(one);
    return NULL;
}

#endif
