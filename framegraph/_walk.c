/* framegraph._speedups, part: a static tree path composed in one walk (see _slots.h).
 *
 * walk_static(target, source, out, rigid[, result]) -> (chain_t, chain_s), or the
 *                                                  answer, or None
 *
 * The C form of what the resolver does for a pair whose path is all static rigid tree
 * edges (framegraph/_resolver.py: Resolver.hops, then framegraph/_evaluate.py:
 * build_plan), in the layout of framegraph/_topology.py:
 *
 *   target, source  Frame objects (spatial); Frame.parent is the tree parent (a Frame or
 *                   None), Frame.up the tree edge into it (an Edge), Frame.name a str
 *   Edge.static     a Transform (or None for a dynamic edge)
 *   Transform       _kind (the TransformKind member `rigid` is passed in), _matrix a
 *                   C-contiguous 4x4 float64 buffer (row-major, last row 0 0 0 1),
 *                   _drift None or a float (the bound |R^T R - I|_F carried by products)
 *   out             a writable C-contiguous 4x4 float64 array, left read-only when
 *                   written (a Transform's matrix is)
 *
 * It climbs from both frames to their root (at most 64 edges each), finds their
 * common ancestor, and writes T_target_source into out: the path's matrices multiplied
 * left to right (post-multiplication, as the notes compose a path), target first. The
 * edges on the target's side are walked against their direction: each is inverted in
 * closed form, [R^T | -R^T t] (framegraph/_scalar.py: invert_flat, the same operation
 * order), which Transform.inverse uses for a rigid rotation within RIGID_DRIFT_LIMIT
 * (1e-13) of orthonormal by its drift (Transform._drift when known, else measured as
 * _rigid_drift measures it); a rotation drifted further (Transform.inverse would first
 * renormalise it) is left to Python. An edge walked in its direction is used as it is. It returns the two name chains, (target, ...,
 * ancestor) and (source, ..., ancestor), as _LazyPath (framegraph/records.py) takes
 * them.
 *
 * Given `result` (the LookupResult class, framegraph/records.py), it returns the
 * answer itself instead of the chains, as Resolver._answer makes it for a pair met the
 * first time: LookupResult(Transform(out, rigid), target, source, _LazyPath(chain_t,
 * chain_s), None), that is the tuple (transform, target name, source name, [lazy path],
 * None), the Transform with its slots _matrix = out, _kind = rigid, _drift = None (what
 * Transform._frozen sets), the _LazyPath with its slots a and b. The three types are
 * the ones bound by bind_slots ("transform", "lazypath") and `result`: the first two
 * allocated by their tp_alloc as object.__new__ does, the answer by tuple.__new__
 * (result, items), as LookupResult.__new__ makes it. With those types not bound it
 * declines (None). `result` not a tuple subclass is a TypeError, raised before anything
 * is written.
 *
 * It returns None, having written nothing, whenever Python must answer instead: a frame
 * more than 64 edges below its root, two trees, an edge that is dynamic or not rigid, an
 * inverted edge drifted past the limit, an object of a type whose slots were not bound. None never means an error; the Python
 * path raises the errors. It runs no Python code (the caller holds the graph's lock).
 */
#include "_slots.h"

#include <math.h>
#include <string.h>

#define WALK_MAX 65     /* frames in a chain: a frame at most 64 edges below its root */
#define DRIFT_LIMIT 1e-13  /* framegraph.transform.RIGID_DRIFT_LIMIT */

/* Slot `id` of o, borrowed, when o's type is bound (NULL: unset, or not bound). */
static inline PyObject *slot_of(PyObject *o, int id)
{
    const fg_slot *sl = &fg_slots[id];
    PyTypeObject *t = Py_TYPE(o);
    if (t == sl->types[0] || t == sl->types[1])
        return *(PyObject **)((char *)o + sl->offset);
    return NULL;
}

/* a and b and their ancestors, each first in its chain (borrowed): both climbed in the
 * same loop, so that the cache misses of the two chains overlap. 0, or -1 past
 * WALK_MAX or on an unbound type. */
static int climb(PyObject *a, PyObject **ca, int *na, PyObject *b, PyObject **cb, int *nb)
{
    int i = 0, j = 0;
    while (a != Py_None || b != Py_None) {
        if (a != Py_None) {
            if (a == NULL || i == WALK_MAX)
                return -1;
            ca[i++] = a;
            a = slot_of(a, SL_F_PARENT);
        }
        if (b != Py_None) {
            if (b == NULL || j == WALK_MAX)
                return -1;
            cb[j++] = b;
            b = slot_of(b, SL_F_PARENT);
        }
    }
    *na = i;
    *nb = j;
    return 0;
}

/* One step of the path: the frame whose tree edge it walks, whether against the edge,
 * and what is read of the edge, in turn. */
typedef struct {
    PyObject *frame, *T, *mat;
    const double *data;  /* the matrix's 16 doubles, when read through numpy's header */
    double drift;        /* Transform._drift, or -1 when not known (None: measured here) */
    int inverted;
} hop;

/* The hops' matrices, read level by level (every edge, then every transform, then every
 * array, then their data) so that the memory reads of one level overlap across hops
 * instead of queueing hop after hop: in a big tree each object is a cache miss. 1: all
 * static and rigid, 0: Python must answer. */
static int read_hops(hop *h, int n, PyObject *rigid)
{
    for (int i = 0; i < n; i++) {
        PyObject *e = slot_of(h[i].frame, SL_F_UP);
        h[i].T = e == NULL ? NULL : slot_of(e, SL_EDGE_STATIC);
        if (h[i].T == NULL || h[i].T == Py_None)
            return 0;
    }
    for (int i = 0; i < n; i++) {
        PyObject *T = h[i].T, *drift = slot_of(T, SL_T_DRIFT);
        h[i].mat = slot_of(T, SL_T_MATRIX);
        if (slot_of(T, SL_T_KIND) != rigid || h[i].mat == NULL || drift == NULL)
            return 0;
        if (drift == Py_None)
            h[i].drift = -1.0;
        else if (PyFloat_CheckExact(drift))
            h[i].drift = PyFloat_AS_DOUBLE(drift);
        else
            return 0;
        /* Transform.inverse's rule: past the limit it renormalises first (Python's) */
        if (h[i].inverted && !(h[i].drift <= DRIFT_LIMIT))
            return 0;
    }
    for (int i = 0; i < n; i++)
        h[i].data = fg_array44(h[i].mat);
#if defined(__GNUC__)
    for (int i = 0; i < n; i++)
        if (h[i].data != NULL) {
            __builtin_prefetch(h[i].data);
            __builtin_prefetch(h[i].data + 8);
        }
#endif
    return 1;
}

/* The 3x4 rows of hop h, inverted when walked against its edge: then its rotation must
 * be orthonormal within the drift limit. 1: done, 0: Python must answer. */
static int hop_rows(const hop *h, double *m)
{
    if (h->data != NULL)
        memcpy(m, h->data, 12 * sizeof(double));
    else {
        int ok = fg_read44(h->mat, m, 12);
        if (ok < 0)
            PyErr_Clear();
        if (ok != 1)
            return 0;
    }
    if (!h->inverted)
        return 1;
    double a = m[0], b = m[1], c = m[2], tx = m[3], d = m[4], g = m[5], k6 = m[6], ty = m[7];
    double i = m[8], j = m[9], k = m[10], tz = m[11];
    if (h->drift < 0.0) {  /* not known: measured as Transform._rigid_drift measures it,
                            * orth_residual (framegraph/_scalar.py), the same operations */
        double c00 = a * a + d * d + i * i - 1.0, c11 = b * b + g * g + j * j - 1.0;
        double c22 = c * c + k6 * k6 + k * k - 1.0, c01 = a * b + d * g + i * j;
        double c02 = a * c + d * k6 + i * k, c12 = b * c + g * k6 + j * k;
        double r = sqrt(c00 * c00 + c11 * c11 + c22 * c22 +
                        2.0 * (c01 * c01 + c02 * c02 + c12 * c12));
        if (!(r <= DRIFT_LIMIT))
            return 0;  /* Transform.inverse would renormalise first */
    }
    m[0] = a; m[1] = d; m[2] = i; m[3] = -(a * tx + d * ty + i * tz);
    m[4] = b; m[5] = g; m[6] = j; m[7] = -(b * tx + g * ty + j * tz);
    m[8] = c; m[9] = k6; m[10] = k; m[11] = -(c * tx + k6 * ty + k * tz);
    return 1;
}

/* acc = acc . m, both 3x4 rows of 4x4 affine matrices (last row 0 0 0 1). */
static void post_multiply(double *acc, const double *m)
{
    for (int r = 0; r < 3; r++) {
        double x = acc[4 * r], y = acc[4 * r + 1], z = acc[4 * r + 2], w = acc[4 * r + 3];
        for (int c = 0; c < 3; c++)
            acc[4 * r + c] = x * m[c] + y * m[4 + c] + z * m[8 + c];
        acc[4 * r + 3] = x * m[3] + y * m[7] + z * m[11] + w;
    }
}

static PyObject *names(PyObject **chain, int n)
{
    PyObject *t = PyTuple_New(n);
    if (t == NULL)
        return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *name = slot_of(chain[i], SL_F_NAME);
        Py_INCREF(name);  /* (checked set by the caller) */
        PyTuple_SET_ITEM(t, i, name);
    }
    return t;
}

/* The answer LookupResult(Transform(m, rigid), a[0], b[0], [_LazyPath(a, b)], None) (see
 * the top); steals a and b. */
static PyObject *answer(PyTypeObject *rt, PyTypeObject *tt, PyTypeObject *lt, PyObject *m,
                        PyObject *rigid, PyObject *a, PyObject *b)
{
    PyObject *T = NULL, *lp = NULL, *cell = NULL, *items = NULL, *args = NULL, *res = NULL;
    T = tt->tp_alloc(tt, 0);
    lp = T == NULL ? NULL : lt->tp_alloc(lt, 0);
    cell = lp == NULL ? NULL : PyList_New(1);
    if (cell == NULL || set_slot(T, SL_T_MATRIX, m) < 0 || set_slot(T, SL_T_KIND, rigid) < 0 ||
        set_slot(T, SL_T_DRIFT, Py_None) < 0 || set_slot(lp, SL_LP_A, a) < 0 ||
        set_slot(lp, SL_LP_B, b) < 0)
        goto done;
    items = PyTuple_New(5);
    if (items == NULL)
        goto done;
    PyList_SET_ITEM(cell, 0, lp);
    lp = NULL;
    PyTuple_SET_ITEM(items, 0, T);
    T = NULL;
    PyTuple_SET_ITEM(items, 1, Py_NewRef(PyTuple_GET_ITEM(a, 0)));
    PyTuple_SET_ITEM(items, 2, Py_NewRef(PyTuple_GET_ITEM(b, 0)));
    PyTuple_SET_ITEM(items, 3, cell);
    cell = NULL;
    PyTuple_SET_ITEM(items, 4, Py_NewRef(Py_None));
    /* tuple.__new__(result, items), as LookupResult.__new__ calls it (so the tuple is set
     * up as CPython sets up any tuple subclass instance) */
    args = PyTuple_Pack(1, items);
    if (args != NULL)
        res = PyTuple_Type.tp_new(rt, args, NULL);
done:
    Py_XDECREF(T);
    Py_XDECREF(lp);
    Py_XDECREF(cell);
    Py_XDECREF(items);
    Py_XDECREF(args);
    Py_DECREF(a);
    Py_DECREF(b);
    return res;
}

PyObject *fg_walk_static(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 4 && !(nargs == 5 && (args[4] == Py_None || PyType_Check(args[4])))) {
        PyErr_SetString(PyExc_TypeError, "walk_static(target, source, out, rigid[, result])");
        return NULL;
    }
    /* the answer's types: `result`, and the bound Transform and _LazyPath */
    PyTypeObject *rt = nargs == 5 && args[4] != Py_None ? (PyTypeObject *)args[4] : NULL;
    PyTypeObject *tt = fg_slots[SL_T_MATRIX].types[0], *lt = fg_slots[SL_LP_A].types[0];
    if (rt != NULL && !PyType_IsSubtype(rt, &PyTuple_Type)) {
        PyErr_SetString(PyExc_TypeError, "walk_static: result must be a tuple subclass");
        return NULL;
    }
    if (rt != NULL && (tt == NULL || lt == NULL))
        Py_RETURN_NONE;  /* (types not bound: Python makes the answer) */
    PyObject *ft[WALK_MAX], *fs[WALK_MAX];
    int nt = 0, ns = 0;
    if (climb(args[0], ft, &nt, args[1], fs, &ns) < 0 || nt == 0 || ns == 0 ||
        ft[nt - 1] != fs[ns - 1])
        Py_RETURN_NONE;  /* too deep, or two trees */
    /* below the common ancestor: ft[0 .. it-1] and fs[0 .. is-1] */
    int it = nt - 1, is = ns - 1;
    while (it > 0 && is > 0 && ft[it - 1] == fs[is - 1]) {
        it--;
        is--;
    }
    for (int i = 0; i <= it; i++)
        if (slot_of(ft[i], SL_F_NAME) == NULL)
            Py_RETURN_NONE;
    for (int i = 0; i <= is; i++)
        if (slot_of(fs[i], SL_F_NAME) == NULL)
            Py_RETURN_NONE;
    hop h[2 * WALK_MAX];
    int n = it + is;
    for (int i = 0; i < n; i++) {
        h[i].inverted = i < it;  /* the target's side, walked upward against each edge */
        h[i].frame = i < it ? ft[i] : fs[n - 1 - i];
    }
    if (!read_hops(h, n, args[3]))
        Py_RETURN_NONE;
    double acc[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}, m[12];
    for (int i = 0; i < n; i++) {
        if (!hop_rows(&h[i], m))
            Py_RETURN_NONE;
        if (i == 0)
            memcpy(acc, m, sizeof acc);
        else
            post_multiply(acc, m);
    }
    double out[16];
    memcpy(out, acc, sizeof acc);
    out[12] = 0.0; out[13] = 0.0; out[14] = 0.0; out[15] = 1.0;
    if (fg_write44(args[2], out, 1) < 0)
        return NULL;
    PyObject *a = names(ft, it + 1), *b = a == NULL ? NULL : names(fs, is + 1);
    if (b == NULL) {
        Py_XDECREF(a);
        return NULL;
    }
    if (rt == NULL) {
        PyObject *res = PyTuple_Pack(2, a, b);
        Py_DECREF(a);
        Py_DECREF(b);
        return res;
    }
    return answer(rt, tt, lt, args[2], args[3], a, b);
}
