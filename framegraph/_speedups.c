/* framegraph._speedups: the hot loops of a live robot's frames, in C.
 *
 * Its functions are each the mirror of a Python reference that stays the fallback:
 * append_sample and joint_samples (a history's appends, _append.c), walk_static (a static
 * tree path, _walk.c), robot_write (a robot's joint state, _robot.c), bind_slots
 * (_slots.c, see _slots.h), and here compose_quat(steps, time, out, similarity, rigid):
 * the same float operations, in the same order, as the pure-Python loop of compose_quat
 * (framegraph/_evaluate.py), which stays the reference and the fallback. It reads the
 * plan's quaternion steps and the edges' histories in the layout documented at the top
 * of framegraph/history.py (Python lists, tuples, ints and floats; nothing is copied or
 * converted up front):
 *
 *   steps  list; per static run a 9-tuple (x, y, z, w, tx, ty, tz, s, kind), per
 *          dynamic edge a 2-tuple (edge, inverted); edge.history is an EdgeHistory,
 *          whose live samples are stamps[head:] and samples[head:]
 *   time   integer nanoseconds (history stamps are int nanoseconds too)
 *   out    a writable C-contiguous buffer of 16 doubles (a 4x4 float64 array): the
 *          product T = [s R(q) | t; 0 0 0 1], row-major
 *
 * An exact sample not decomposed yet (Sample._parts None) is read from its own matrix when
 * it is rigid (Transform._matrix, a 4x4 float64 buffer), by the same Shepperd steps that
 * Sample.parts() runs in Python.
 *
 * It returns the product's kind (`similarity` if any step is one, else `rigid`), or
 * None whenever the Python loop must run instead: a time outside a history, slerp
 * constants of an interval not computed yet, a sample without a quaternion, anything
 * unexpected. None never means an error; the Python path raises the errors.
 *
 * Built with -ffp-contract=off (see setup.py) so that no multiply-add is fused: the
 * results are those of the Python loop, bit for bit (tests/test_speedups.py).
 */
#include "_slots.h"

#include <math.h>

#include "_shepperd.h"

static PyObject *k_rigid;  /* the `rigid` kind of the call in progress (borrowed) */

/* A rigid sample's own quaternion and translation, from its 4x4 matrix: Shepperd's method,
 * the same operations in the same order as quaternion._quat_from_rows (scale 1), which
 * Sample.parts() would use. 1: done, 0: fall back (not rigid, not a 4x4 float64). */
static int rigid_parts(PyObject *smp, double *q, double *v, PyObject **kind)
{
    PyObject *T = get_slot(smp, SL_S_TRANSFORM);
    if (T == NULL)
        return -1;
    PyObject *k = get_slot(T, SL_T_KIND);
    if (k == NULL) {
        Py_DECREF(T);
        return -1;
    }
    Py_DECREF(k);  /* an enum member: immortal for our purposes */
    if (k != k_rigid) {
        Py_DECREF(T);
        return 0;
    }
    PyObject *mat = get_slot(T, SL_T_MATRIX);
    Py_DECREF(T);
    if (mat == NULL)
        return -1;
    double m[12];
    int ok = fg_read44(mat, m, 12);
    Py_DECREF(mat);
    if (ok == 1) {
        shepperd(m, q);
        v[0] = m[3]; v[1] = m[7]; v[2] = m[11];
        *kind = k_rigid;
    }
    return ok;
}

/* Item i of a tuple as a double; -1 with an exception set on failure. */
static int item_double(PyObject *tup, Py_ssize_t i, double *out)
{
    PyObject *o = PyTuple_GET_ITEM(tup, i);
    if (PyFloat_CheckExact(o)) {
        *out = PyFloat_AS_DOUBLE(o);
        return 0;
    }
    *out = PyFloat_AsDouble(o);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

/* One dynamic edge at time t as unit quaternion, translation, scale and kind (a
 * borrowed reference, kept alive by the history). 1: done, 0: fall back, -1: error. */
static int edge_at(PyObject *edge, long long t, double *q, double *v, double *s,
                   PyObject **kind)
{
    int rc = 0;
    PyObject *h = NULL, *stamps = NULL, *samples = NULL, *a = NULL, *nxt = NULL;
    h = get_slot(edge, SL_EDGE_HISTORY);
    if (h == NULL)
        return -1;
    if (h == Py_None)
        goto done;
    stamps = get_slot(h, SL_H_STAMPS);
    samples = get_slot(h, SL_H_SAMPLES);
    if (stamps == NULL || samples == NULL) {
        rc = -1;
        goto done;
    }
    if (!PyList_CheckExact(stamps) || !PyList_CheckExact(samples))
        goto done;
    Py_ssize_t n = PyList_GET_SIZE(stamps);
    if (n == 0 || PyList_GET_SIZE(samples) != n)
        goto done;
    /* the first live sample: history.head (the items before it were dropped) */
    PyObject *head_obj = get_slot(h, SL_H_HEAD);
    if (head_obj == NULL) {
        rc = -1;
        goto done;
    }
    Py_ssize_t head = PyLong_CheckExact(head_obj) ? PyLong_AsSsize_t(head_obj) : -1;
    Py_DECREF(head_obj);
    if (head < 0 || head >= n) {
        rc = PyErr_Occurred() ? -1 : 0;
        goto done;
    }
    long long first, last, si;
    if (list_ll(stamps, head, &first) < 0 || list_ll(stamps, n - 1, &last) < 0) {
        rc = -1;
        goto done;
    }
    if (!(first <= t && t <= last))
        goto done;  /* the Python path raises the extrapolation error */
    Py_ssize_t lo = head, hi = n;  /* bisect_left over the live samples */
    while (lo < hi) {
        Py_ssize_t mid = (lo + hi) / 2;
        long long m;
        if (list_ll(stamps, mid, &m) < 0) {
            rc = -1;
            goto done;
        }
        if (m < t)
            lo = mid + 1;
        else
            hi = mid;
    }
    if (list_ll(stamps, lo, &si) < 0) {
        rc = -1;
        goto done;
    }
    if (si == t) {  /* exactly at a sample: its own parts ((x, y, z, w), (tx, ty, tz), s) */
        PyObject *smp = PyList_GET_ITEM(samples, lo);
        PyObject *parts = get_slot(smp, SL_S_PARTS);
        if (parts == NULL) {
            rc = -1;
            goto done;
        }
        if (!PyTuple_CheckExact(parts) || PyTuple_GET_SIZE(parts) != 3) {
            Py_DECREF(parts);  /* not decomposed yet: from the matrix, if rigid */
            rc = rigid_parts(smp, q, v, kind);
            *s = 1.0;
            goto done;
        }
        PyObject *pq = PyTuple_GET_ITEM(parts, 0), *pt = PyTuple_GET_ITEM(parts, 1);
        PyObject *ps = PyTuple_GET_ITEM(parts, 2);
        int bad = !PyTuple_CheckExact(pq) || PyTuple_GET_SIZE(pq) != 4 ||
                  !PyTuple_CheckExact(pt) || PyTuple_GET_SIZE(pt) != 3;
        if (!bad) {
            for (int k = 0; k < 4 && !bad; k++)
                bad = item_double(pq, k, &q[k]) < 0;
            for (int k = 0; k < 3 && !bad; k++)
                bad = item_double(pt, k, &v[k]) < 0;
            if (!bad) {
                *s = PyFloat_AsDouble(ps);
                bad = (*s == -1.0 && PyErr_Occurred());
            }
        }
        Py_DECREF(parts);
        if (bad) {
            rc = PyErr_Occurred() ? -1 : 0;
            goto done;
        }
        PyObject *k = get_slot(smp, SL_S_KIND);
        if (k == NULL) {
            rc = -1;
            goto done;
        }
        *kind = k;  /* an enum member: immortal for our purposes */
        Py_DECREF(k);
        rc = 1;
        goto done;
    }
    /* between samples lo - 1 and lo: the interval's slerp constants, kept on its first
     * sample as (next sample, constants) by history._interval */
    a = PyList_GET_ITEM(samples, lo - 1);
    Py_INCREF(a);
    nxt = get_slot(a, SL_S_NEXT);
    if (nxt == NULL) {
        rc = -1;
        goto done;
    }
    if (!PyTuple_CheckExact(nxt) || PyTuple_GET_SIZE(nxt) != 2 ||
        PyTuple_GET_ITEM(nxt, 0) != PyList_GET_ITEM(samples, lo))
        goto done;  /* not computed yet (or stale): the Python path computes them */
    PyObject *c = PyTuple_GET_ITEM(nxt, 1);
    if (!PyTuple_CheckExact(c) || PyTuple_GET_SIZE(c) != 21)
        goto done;
    double d[20];
    long long s0;
    if (item_ll(PyTuple_GET_ITEM(c, 0), &s0) < 0) {
        rc = -1;
        goto done;
    }
    d[0] = 0.0;
    for (int k = 1; k < 20; k++) {
        if (k == 10 || k == 11) {  /* omega, 1 / sin(omega): None when nearly equal */
            if (PyTuple_GET_ITEM(c, k) == Py_None) {
                d[k] = NAN;
                continue;
            }
        }
        if (item_double(c, k, &d[k]) < 0) {
            rc = -1;
            goto done;
        }
    }
    /* (s0, inv_dt, ax, ay, az, aw, bx, by, bz, bw, omega, inv_so,
     *  px, py, pz, dx, dy, dz, sa, ds, kind) */
    double u = (double)(t - s0) * d[1];
    double wa, wb;
    if (PyTuple_GET_ITEM(c, 10) == Py_None) {
        wa = 1.0 - u;
        wb = u;
    }
    else {
        wa = sin((1.0 - u) * d[10]) * d[11];
        wb = sin(u * d[10]) * d[11];
    }
    double x = wa * d[2] + wb * d[6], y = wa * d[3] + wb * d[7];
    double z = wa * d[4] + wb * d[8], w = wa * d[5] + wb * d[9];
    double nrm = 1.0 / sqrt(x * x + y * y + z * z + w * w);
    q[0] = x * nrm;
    q[1] = y * nrm;
    q[2] = z * nrm;
    q[3] = w * nrm;
    v[0] = d[12] + u * d[15];
    v[1] = d[13] + u * d[16];
    v[2] = d[14] + u * d[17];
    *s = d[18] + u * d[19];
    *kind = PyTuple_GET_ITEM(c, 20);
    rc = 1;
done:
    if (rc < 0)
        PyErr_Clear();  /* never raise from here: the Python path explains */
    if (rc < 0)
        rc = 0;
    Py_XDECREF(h);
    Py_XDECREF(stamps);
    Py_XDECREF(samples);
    Py_XDECREF(a);
    Py_XDECREF(nxt);
    return rc;
}

static PyObject *compose_quat(PyObject *Py_UNUSED(self), PyObject *args)
{
    PyObject *steps, *out, *similarity, *rigid;
    long long t;
    if (!PyArg_ParseTuple(args, "O!LOOO:compose_quat", &PyList_Type, &steps, &t, &out,
                          &similarity, &rigid))
        return NULL;
    k_rigid = rigid;
    double qx = 0.0, qy = 0.0, qz = 0.0, qw = 1.0, tx = 0.0, ty = 0.0, tz = 0.0, sc = 1.0;
    int similar = 0;
    Py_ssize_t n = PyList_GET_SIZE(steps);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *step = PyList_GET_ITEM(steps, i);
        double x, y, z, w, vx, vy, vz, s;
        PyObject *kind = NULL;
        if (!PyTuple_CheckExact(step))
            Py_RETURN_NONE;
        Py_ssize_t len = PyTuple_GET_SIZE(step);
        if (len == 9) {  /* a static run */
            double p[8];
            for (int k = 0; k < 8; k++) {
                if (item_double(step, k, &p[k]) < 0) {
                    PyErr_Clear();
                    Py_RETURN_NONE;
                }
            }
            x = p[0]; y = p[1]; z = p[2]; w = p[3];
            vx = p[4]; vy = p[5]; vz = p[6]; s = p[7];
            kind = PyTuple_GET_ITEM(step, 8);
        }
        else if (len == 2) {  /* a dynamic edge, maybe walked against its direction */
            double q[4], v[3];
            int r = edge_at(PyTuple_GET_ITEM(step, 0), t, q, v, &s, &kind);
            if (r <= 0)
                Py_RETURN_NONE;
            x = q[0]; y = q[1]; z = q[2]; w = q[3];
            vx = v[0]; vy = v[1]; vz = v[2];
            int inverted = PyObject_IsTrue(PyTuple_GET_ITEM(step, 1));
            if (inverted < 0) {
                PyErr_Clear();
                Py_RETURN_NONE;
            }
            if (inverted) {  /* q*, -R(q*) v / s, 1 / s */
                double cx = y * vz - z * vy, cy = z * vx - x * vz, cz = x * vy - y * vx;
                s = 1.0 / s;
                vx = -s * (vx - 2.0 * (w * cx - y * cz + z * cy));
                vy = -s * (vy - 2.0 * (w * cy - z * cx + x * cz));
                vz = -s * (vz - 2.0 * (w * cz - x * cy + y * cx));
                x = -x; y = -y; z = -z;
            }
        }
        else
            Py_RETURN_NONE;
        if (kind == similarity)
            similar = 1;
        else if (kind != rigid)
            Py_RETURN_NONE;
        /* acc = acc o step: t += sc R(q) v, q = q q_step, sc = sc s */
        double cx = qy * vz - qz * vy, cy = qz * vx - qx * vz, cz = qx * vy - qy * vx;
        tx += sc * (vx + 2.0 * (qw * cx + qy * cz - qz * cy));
        ty += sc * (vy + 2.0 * (qw * cy + qz * cx - qx * cz));
        tz += sc * (vz + 2.0 * (qw * cz + qx * cy - qy * cx));
        double nx = qw * x + qx * w + qy * z - qz * y, ny = qw * y - qx * z + qy * w + qz * x;
        double nz = qw * z + qx * y - qy * x + qz * w, nw = qw * w - qx * x - qy * y - qz * z;
        qx = nx; qy = ny; qz = nz; qw = nw;
        sc *= s;
    }
    double nrm = 1.0 / sqrt(qx * qx + qy * qy + qz * qz + qw * qw);
    double x = qx * nrm, y = qy * nrm, z = qz * nrm, w = qw * nrm;
    double xx = x * x, yy = y * y, zz = z * z, xy = x * y, xz = x * z, yz = y * z;
    double wx = w * x, wy = w * y, wz = w * z;
    double m[16];
    m[0] = sc * (1 - 2 * (yy + zz)); m[1] = sc * 2 * (xy - wz); m[2] = sc * 2 * (xz + wy);
    m[3] = tx;
    m[4] = sc * 2 * (xy + wz); m[5] = sc * (1 - 2 * (xx + zz)); m[6] = sc * 2 * (yz - wx);
    m[7] = ty;
    m[8] = sc * 2 * (xz - wy); m[9] = sc * 2 * (yz + wx); m[10] = sc * (1 - 2 * (xx + yy));
    m[11] = tz;
    m[12] = 0.0; m[13] = 0.0; m[14] = 0.0; m[15] = 1.0;
    if (fg_write44(out, m, 0) < 0)
        return NULL;
    PyObject *res = similar ? similarity : rigid;
    Py_INCREF(res);
    return res;
}

static PyMethodDef methods[] = {
    {"compose_quat", compose_quat, METH_VARARGS,
     "compose_quat(steps, time, out, similarity, rigid) -> kind or None\n\n"
     "framegraph._evaluate.compose_quat's loop in C (see the module source)."},
    {"bind_slots", fg_bind_slots, METH_VARARGS,
     "bind_slots(kind, type): read the slots of `type` (edge, history, sample, transform) "
     "directly (see the source)."},
    {"append_sample", (PyCFunction)(void (*)(void))fg_append_sample, METH_FASTCALL,
     "append_sample(history, sample) -> bool\n\nEdgeHistory.insert's append case in C."},
    {"joint_samples", (PyCFunction)(void (*)(void))fg_joint_samples, METH_FASTCALL,
     "joint_samples(histories, cls, stamp, kind, parts) -> list of the new samples"},
    {"robot_write", (PyCFunction)(void (*)(void))fg_robot_write, METH_FASTCALL,
     "robot_write(state, positions, stamp, ns, edges, oldest, cls, rigid, mono) -> "
     "(edges, samples) or None\n\nA robot's joint state written in one call (_robot.c)."},
    {"walk_static", (PyCFunction)(void (*)(void))fg_walk_static, METH_FASTCALL,
     "walk_static(target, source, out, rigid[, result]) -> (chain_t, chain_s), the "
     "answer (a `result`), or None\n\n"
     "A static rigid tree path composed in one walk (_walk.c)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "framegraph._speedups",
    "The path evaluator and a history's appends in C (optional; framegraph works without "
    "them).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__speedups(void)
{
    if (fg_slots_init() < 0 || fg_append_init() < 0)
        return NULL;
    return PyModule_Create(&module);
}
