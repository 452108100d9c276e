/* framegraph._speedups, part: a robot's joint state written in one call (the Python
 * reference is framegraph/robots.py, _write, with RobotModel.resolve and
 * framegraph/_apply.py, _add; the caller is framegraph._apply.write_joint_state).
 *
 * robot_write(state, positions, stamp, ns, edges, oldest, cls, rigid, mono)
 *     -> (edges, samples), or None
 *
 *   state      RobotModel.c_state: the tuple (index, lower, upper, lead, followers, mult,
 *              off, positions, stamps, hints, angular, basis, edge_keys) of the model's
 *              own objects (the lists are the model's, changed in place here), basis the
 *              bytes of JointKernel.basis (n x 64 doubles)
 *   positions  the caller's mapping of joint names to positions
 *   stamp, ns  the write's stamp: float seconds, and the same as int nanoseconds
 *   edges      the topology's dict (parent, child) -> Edge
 *   oldest     ns + the graph's cache window (int): an edge whose newest sample is newer
 *              than that is left to the general path, which explains
 *   cls, rigid JointSample and TransformKind.RIGID
 *   mono       time.monotonic() of the write, each edge's last_arrival
 *
 * It runs the Python path's steps in its order: the named joints in the mapping's order
 * (a mimic joint's followers after them), then the robot's other joints with an older
 * stamp; each one's pose by the kernel's formula (_joint_pose.h); one JointSample per
 * joint inserted into its edge's history (fg_insert_joint_samples, as
 * _apply.add_joint_samples does); each edge's last_arrival and arrival_wall; the model's
 * positions, stamps and hints. The caller holds the graph's lock and the robots' lock,
 * counts the version and tells the listeners.
 *
 * Everything is checked before anything is written. It returns None, with nothing
 * changed, wherever Python must decide, and Python then raises the right error or takes
 * its general path: a name that is unknown or not a str, a fixed or mimic joint named, a
 * position that is not a float or int, not finite or outside its limits, one joint named
 * twice, no joint named, fewer than half the joints to write (the Python path uses
 * numpy's matrices then), a joint with a newer sample than the stamp, an edge that is
 * missing, static, a projection or outside the cache window, a type not bound. */
#include "_slots.h"

#include "_joint_pose.h"

enum { ROBOT_MAX_JOINTS = 256 };
static const double PI = 3.141592653589793;  /* math.pi */

/* An exact float or int as a double: 0 done, -1 anything else (no exception). */
static inline int number_value(PyObject *o, double *out)
{
    if (PyFloat_CheckExact(o)) {
        *out = PyFloat_AS_DOUBLE(o);
        return 0;
    }
    if (!PyLong_CheckExact(o))
        return -1;
    *out = PyLong_AsDouble(o);
    if (*out == -1.0 && PyErr_Occurred()) {
        PyErr_Clear();
        return -1;
    }
    return 0;
}

/* Item i of a list of numbers as a double (number_value). */
static inline int list_double(PyObject *list, Py_ssize_t i, double *out)
{
    return number_value(PyList_GET_ITEM(list, i), out);
}

/* A position given by the caller as a double: 0 done, -1 decline (not a number, or not
 * finite). */
static int position_value(PyObject *v, double *out)
{
    return number_value(v, out) == 0 && isfinite(*out) ? 0 : -1;
}

/* The index of an exact int in [0, n), or -1. */
static inline Py_ssize_t joint_index(PyObject *o, Py_ssize_t n)
{
    if (o == NULL || !PyLong_CheckExact(o))
        return -1;
    Py_ssize_t i = PyLong_AsSsize_t(o);
    if (i == -1 && PyErr_Occurred()) {
        PyErr_Clear();
        return -1;
    }
    return (i >= 0 && i < n) ? i : -1;
}

PyObject *fg_robot_write(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 9 || !PyTuple_CheckExact(args[0]) || PyTuple_GET_SIZE(args[0]) != 13 ||
        !PyFloat_CheckExact(args[2]) || !PyLong_CheckExact(args[3]) ||
        !PyDict_CheckExact(args[4]) || !PyLong_CheckExact(args[5]) || !PyType_Check(args[6]) ||
        !PyFloat_CheckExact(args[8])) {
        PyErr_SetString(PyExc_TypeError, "robot_write(state, positions, stamp, ns, edges, "
                        "oldest, cls, rigid, mono): see framegraph/_robot.c");
        return NULL;
    }
    PyObject *state = args[0], *positions = args[1], *stamp_obj = args[2], *ns_obj = args[3];
    PyObject *edges = args[4], *rigid = args[7], *mono = args[8];
    PyTypeObject *cls = (PyTypeObject *)args[6];
    PyObject *index = PyTuple_GET_ITEM(state, 0), *lower = PyTuple_GET_ITEM(state, 1);
    PyObject *upper = PyTuple_GET_ITEM(state, 2), *lead = PyTuple_GET_ITEM(state, 3);
    PyObject *followers = PyTuple_GET_ITEM(state, 4), *mult = PyTuple_GET_ITEM(state, 5);
    PyObject *off = PyTuple_GET_ITEM(state, 6), *pos = PyTuple_GET_ITEM(state, 7);
    PyObject *stamps = PyTuple_GET_ITEM(state, 8), *hints = PyTuple_GET_ITEM(state, 9);
    PyObject *angular = PyTuple_GET_ITEM(state, 10), *basis = PyTuple_GET_ITEM(state, 11);
    PyObject *keys = PyTuple_GET_ITEM(state, 12);
    if (!PyDict_CheckExact(positions) || !PyDict_CheckExact(index) ||
        !PyDict_CheckExact(followers) || !PyList_CheckExact(pos) || !PyBytes_CheckExact(basis))
        Py_RETURN_NONE;
    Py_ssize_t n = PyList_GET_SIZE(pos);
    PyObject *lists[] = {lower, upper, lead, mult, off, stamps, hints, angular, keys};
    for (size_t k = 0; k < sizeof lists / sizeof lists[0]; k++)
        if (!PyList_CheckExact(lists[k]) || PyList_GET_SIZE(lists[k]) != n)
            Py_RETURN_NONE;
    if (n == 0 || n > ROBOT_MAX_JOINTS ||
        PyBytes_GET_SIZE(basis) != n * 64 * (Py_ssize_t)sizeof(double))
        Py_RETURN_NONE;
    const double stamp = PyFloat_AS_DOUBLE(stamp_obj);
    long long oldest = as_ll(args[5]);
    if (oldest == -1 && PyErr_Occurred()) {
        PyErr_Clear();
        Py_RETURN_NONE;
    }

    /* the new positions (q), the joints to write in order (order), checked */
    double q[ROBOT_MAX_JOINTS];
    Py_ssize_t order[ROBOT_MAX_JOINTS];
    char chosen[ROBOT_MAX_JOINTS] = {0};
    Py_ssize_t count = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double s;
        if (list_double(pos, i, &q[i]) < 0 || list_double(stamps, i, &s) < 0 || s > stamp)
            Py_RETURN_NONE;  /* (a joint with a newer sample: the general path) */
    }
    Py_ssize_t it = 0;
    PyObject *name, *value;
    while (PyDict_Next(positions, &it, &name, &value)) {
        if (!PyUnicode_CheckExact(name))
            Py_RETURN_NONE;
        PyObject *io = PyDict_GetItemWithError(index, name);
        Py_ssize_t i = joint_index(io, n);
        double v, lo, hi;
        if (i < 0 || chosen[i] || joint_index(PyList_GET_ITEM(lead, i), n) != i ||
            position_value(value, &v) < 0 || list_double(lower, i, &lo) < 0 ||
            list_double(upper, i, &hi) < 0 || !(lo <= v && v <= hi)) {
            PyErr_Clear();
            Py_RETURN_NONE;
        }
        q[i] = v;
        chosen[i] = 1;
        order[count++] = i;
    }
    if (count == 0)
        Py_RETURN_NONE;
    if (PyDict_GET_SIZE(followers) > 0) {  /* mimic joints follow: q = mult q[lead] + off */
        Py_ssize_t given = count;
        for (Py_ssize_t k = 0; k < given; k++) {
            PyObject *key = PyList_GET_ITEM(lead, order[k]);  /* (the joint's own index) */
            PyObject *fl = PyDict_GetItemWithError(followers, key);
            if (fl == NULL) {
                if (PyErr_Occurred()) {
                    PyErr_Clear();
                    Py_RETURN_NONE;
                }
                continue;
            }
            if (!PyList_CheckExact(fl))
                Py_RETURN_NONE;
            for (Py_ssize_t j = 0; j < PyList_GET_SIZE(fl); j++) {
                Py_ssize_t f = joint_index(PyList_GET_ITEM(fl, j), n);
                double m, o;
                if (f < 0 || chosen[f] || list_double(mult, f, &m) < 0 ||
                    list_double(off, f, &o) < 0)
                    Py_RETURN_NONE;
                q[f] = m * q[order[k]] + o;
                chosen[f] = 1;
                order[count++] = f;
            }
        }
    }
    for (Py_ssize_t i = 0; i < n && count < n; i++) {
        double s;
        if (!chosen[i] && list_double(stamps, i, &s) == 0 && s < stamp)
            order[count++] = i;  /* the others hold their positions at this stamp */
    }
    if (2 * count < n)
        Py_RETURN_NONE;

    /* every edge checked before anything is written */
    PyObject *chosen_edges = PyList_New(count), *histories = PyList_New(count);
    PyObject *parts = PyList_New(count), *samples = NULL, *result = NULL;
    if (chosen_edges == NULL || histories == NULL || parts == NULL)
        goto done;
    for (Py_ssize_t k = 0; k < count; k++) {
        PyObject *e = PyDict_GetItemWithError(edges, PyList_GET_ITEM(keys, order[k]));
        if (e == NULL) {
            if (PyErr_Occurred())
                goto done;
            goto decline;
        }
        Py_INCREF(e);
        PyList_SET_ITEM(chosen_edges, k, e);
        PyObject *h = get_slot(e, SL_EDGE_HISTORY);
        if (h == NULL)
            goto done;
        PyList_SET_ITEM(histories, k, h);
        PyObject *proj = get_slot(e, SL_E_PROJECTION);
        if (proj == NULL)
            goto done;
        Py_DECREF(proj);  /* (compared by identity only) */
        if (h == Py_None || proj != Py_False)
            goto decline;
        PyObject *hs = get_slot(h, SL_H_STAMPS);
        if (hs == NULL)
            goto done;
        long long last = 0;
        int ok = PyList_CheckExact(hs);
        Py_ssize_t m = ok ? PyList_GET_SIZE(hs) : 0;
        if (ok && m > 0)
            ok = list_ll(hs, m - 1, &last) == 0 && !(oldest < last);
        Py_DECREF(hs);
        if (!ok) {
            PyErr_Clear();
            goto decline;
        }
    }

    /* written: the samples, the edges' arrival, the model's state */
    const double *b = (const double *)PyBytes_AS_STRING(basis);
    for (Py_ssize_t k = 0; k < count; k++) {
        double m[16], qq[4];
        joint_pose(b + 64 * order[k], q[order[k]], m, qq);
        PyObject *p = parts_tuple(qq, m);
        if (p == NULL)
            goto done;
        PyList_SET_ITEM(parts, k, p);
    }
    samples = fg_insert_joint_samples(histories, cls, ns_obj, rigid, parts);
    if (samples == NULL)
        goto done;
    for (Py_ssize_t k = 0; k < count; k++) {
        PyObject *e = PyList_GET_ITEM(chosen_edges, k);
        if (set_slot(e, SL_E_ARRIVAL, mono) < 0 || set_slot(e, SL_E_WALL, Py_None) < 0)
            goto done;
    }
    for (Py_ssize_t k = 0; k < count; k++) {
        Py_ssize_t i = order[k];
        PyObject *x = PyFloat_FromDouble(q[i]);
        if (x == NULL)
            goto done;
        double hint;
        int far = PyList_GET_ITEM(angular, i) == Py_True && list_double(hints, i, &hint) == 0
                  && fabs(q[i] - hint) > PI;
        if (far) {  /* the edge alone could not tell this angle from one 2 pi apart */
            Py_INCREF(x);
            PyObject *old = PyList_GET_ITEM(hints, i);
            PyList_SET_ITEM(hints, i, x);
            Py_DECREF(old);
        }
        PyObject *old = PyList_GET_ITEM(pos, i);
        PyList_SET_ITEM(pos, i, x);
        Py_DECREF(old);
        Py_INCREF(stamp_obj);
        old = PyList_GET_ITEM(stamps, i);
        PyList_SET_ITEM(stamps, i, stamp_obj);
        Py_DECREF(old);
    }
    result = PyTuple_Pack(2, chosen_edges, samples);
    goto done;
decline:
    result = Py_NewRef(Py_None);
done:
    Py_XDECREF(chosen_edges);
    Py_XDECREF(histories);
    Py_XDECREF(parts);
    Py_XDECREF(samples);
    return result;
}
