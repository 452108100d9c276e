/* framegraph._ckernels: batch kernels that numpy cannot do in one pass over memory.
 *
 * joint_poses (a whole arm's joint matrices and rotations, described where it is defined
 * below), and apply_affine(m, points, out): out = points @ A.T + t for a spatial
 * transform whose top three rows are m = [A | t] (12 doubles, row-major), points and
 * out (N, 3) float64 arrays. It reads each point once and writes each result once, so
 * it runs at the speed of a copy of the same bytes (a BLAS product plus a separate
 * "+= t" pass reads and writes everything twice, and a (3, 3) x (3, N) product is
 * badly suited to BLAS anyway).
 *
 * Layout contract (checked here; the caller, framegraph._kernels.apply_affine, passes
 * exactly this): m a C-contiguous buffer of 12 doubles; points a C-contiguous buffer of
 * 3 N doubles; out a writable C-contiguous buffer of 3 N doubles, not overlapping points.
 * Row k of the result is, in this order of operations,
 *
 *     out[3k + i] = ((m[4i] * x + m[4i + 1] * y) + m[4i + 2] * z) + m[4i + 3]
 *
 * (built with -ffp-contract=off, see setup.py: no fused multiply-add), which is the
 * numpy fallback's arithmetic too, up to BLAS's summation order. It returns True when
 * every coordinate of points is finite, False otherwise (the finiteness check of the
 * input, done in the same pass: the caller then raises the detailed error). The GIL is
 * released during the loop. Only the buffer protocol is used (no numpy headers).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "_joint_pose.h"

static PyObject *apply_affine(PyObject *self, PyObject *args)
{
    Py_buffer m = {0}, p = {0}, o = {0};
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*w*", &m, &p, &o))
        return NULL;
    if (!PyBuffer_IsContiguous(&m, 'C') || !PyBuffer_IsContiguous(&p, 'C')
        || !PyBuffer_IsContiguous(&o, 'C') || m.len != 12 * (Py_ssize_t)sizeof(double)
        || p.len % (3 * (Py_ssize_t)sizeof(double)) != 0 || o.len != p.len) {
        PyErr_SetString(PyExc_ValueError,
                        "apply_affine needs m (12 doubles), points and out (3 N doubles "
                        "each), all C-contiguous");
        goto done;
    }
    {
        const char *pb = (const char *)p.buf, *ob = (const char *)o.buf;
        if (pb < ob + o.len && ob < pb + p.len) {
            PyErr_SetString(PyExc_ValueError, "apply_affine: out overlaps points");
            goto done;
        }
    }
    {
        const double *a = (const double *)m.buf;
        const double *src = (const double *)p.buf;
        double *dst = (double *)o.buf;
        const Py_ssize_t n = p.len / (3 * (Py_ssize_t)sizeof(double));
        const double a0 = a[0], a1 = a[1], a2 = a[2], t0 = a[3];
        const double a4 = a[4], a5 = a[5], a6 = a[6], t1 = a[7];
        const double a8 = a[8], a9 = a[9], a10 = a[10], t2 = a[11];
        double probe = 0.0; /* 0 * v is 0 for finite v, NaN for NaN and +-inf */
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t k = 0; k < n; k++) {
            const double x = src[3 * k], y = src[3 * k + 1], z = src[3 * k + 2];
            dst[3 * k] = a0 * x + a1 * y + a2 * z + t0;
            dst[3 * k + 1] = a4 * x + a5 * y + a6 * z + t1;
            dst[3 * k + 2] = a8 * x + a9 * y + a10 * z + t2;
            probe += 0.0 * x + 0.0 * y + 0.0 * z;
        }
        Py_END_ALLOW_THREADS
        result = (probe == 0.0) ? Py_True : Py_False;
        Py_INCREF(result);
    }
done:
    PyBuffer_Release(&m);
    PyBuffer_Release(&p);
    PyBuffer_Release(&o);
    return result;
}

/* ---------------------------------------------------------------- joint_poses
 * joint_poses(basis, q) -> list: the rotations and translations of n moving joints at
 * positions q, by framegraph._kinematics.JointKernel's formula T(q) = P + cos q U +
 * sin q V + q W (basis: n x 4 x 16 doubles, the rows P, U, V, W of each joint,
 * C-contiguous; q a list of n floats): per joint ((x, y, z, w), (tx, ty, tz), 1.0), the
 * quaternion of the matrix T(q) by shepperd (what Sample.parts() computes from that
 * matrix) and its translation, the layout of Sample._parts. */
static PyObject *joint_poses(PyObject *Py_UNUSED(self), PyObject *args)
{
    Py_buffer basis = {0};
    PyObject *q, *result = NULL;
    if (!PyArg_ParseTuple(args, "y*O!:joint_poses", &basis, &PyList_Type, &q))
        return NULL;
    Py_ssize_t n = PyList_GET_SIZE(q);
    if (!PyBuffer_IsContiguous(&basis, 'C') || basis.len != n * 64 * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "joint_poses needs basis (n x 64 doubles, "
                        "C-contiguous) and q (a list of n floats)");
        goto done;
    }
    result = PyList_New(n);
    if (result == NULL)
        goto done;
    const double *b = (const double *)basis.buf;
    double m[16];
    for (Py_ssize_t k = 0; k < n; k++, b += 64) {
        double x = PyFloat_AsDouble(PyList_GET_ITEM(q, k));
        if (x == -1.0 && PyErr_Occurred()) {
            Py_CLEAR(result);
            goto done;
        }
        double qq[4];
        joint_pose(b, x, m, qq);
        PyObject *parts = parts_tuple(qq, m);
        if (parts == NULL) {
            Py_CLEAR(result);
            goto done;
        }
        PyList_SET_ITEM(result, k, parts);
    }
done:
    PyBuffer_Release(&basis);
    return result;
}

static PyMethodDef methods[] = {
    {"apply_affine", apply_affine, METH_VARARGS,
     "apply_affine(m, points, out) -> bool: out = points @ A.T + t for m = [A | t] (12 "
     "doubles, row-major), points and out C-contiguous (N, 3) float64; True when every "
     "coordinate of points is finite. The GIL is released."},
    {"joint_poses", joint_poses, METH_VARARGS,
     "joint_poses(basis, q) -> list of parts: JointKernel's joint rotations and "
     "translations in one pass (see the source)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_ckernels",
                                    "Batch kernels in one pass over memory.", -1, methods};

PyMODINIT_FUNC PyInit__ckernels(void) { return PyModule_Create(&module); }
