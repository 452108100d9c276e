/* framegraph._speedups, part: a history's appends in C (see _slots.h, and the Python
 * reference in framegraph/history.py, EdgeHistory.insert and insert_joint_samples). */
#include "_slots.h"

/* ---------------------------------------------------------------- append_sample
 * append_sample(history, sample) -> bool: EdgeHistory.insert's usual case in C, the same
 * steps as the Python code of framegraph/history.py (which stays the reference and the
 * fallback): when the sample is newer than the newest one, append its stamp and itself,
 * then drop the oldest live sample by moving `head` on (a stream at a steady rate), or
 * call the history's own _prune / _compact. False, with nothing changed, when Python must
 * insert (an older or equal stamp, or anything unexpected). */
static int attr_ll(PyObject *o, int id, long long *out)
{
    PyObject *v = get_slot(o, id);
    if (v == NULL)
        return -1;
    int rc = PyLong_CheckExact(v) ? 0 : -1;
    if (rc == 0) {
        *out = as_ll(v);
        rc = (*out == -1 && PyErr_Occurred()) ? -1 : 0;
    }
    Py_DECREF(v);
    return rc;
}

static PyObject *s_insert, *s_prune, *s_compact, *v_cache_duration;

enum { COMPACT_MIN = 16, COMPACT_RATIO = 8 };  /* history._COMPACT_MIN, _COMPACT_RATIO */

static PyObject *call_method(PyObject *h, PyObject *name)
{
    PyObject *r = PyObject_CallMethodNoArgs(h, name);
    if (r == NULL)
        return NULL;
    Py_DECREF(r);
    Py_RETURN_TRUE;
}

/* 1: appended; 0: Python must insert (nothing changed); -1: an error is set. */
int fg_append_one(PyObject *h, PyObject *smp)
{
    PyObject *stamp_obj = get_slot(smp, SL_S_STAMP);
    if (stamp_obj == NULL)
        return -1;
    PyObject *stamps = get_slot(h, SL_H_STAMPS);
    PyObject *samples = get_slot(h, SL_H_SAMPLES);
    PyObject *res = NULL;
    int rc = -1;
    long long stamp, head, dur, max_samples, last, first;
    if (stamps == NULL || samples == NULL)
        goto done;
    if (!PyLong_CheckExact(stamp_obj) || !PyList_CheckExact(stamps) ||
        !PyList_CheckExact(samples) || PyList_GET_SIZE(samples) != PyList_GET_SIZE(stamps))
        goto fall_back;
    stamp = as_ll(stamp_obj);
    if (stamp == -1 && PyErr_Occurred())
        goto fall_back;
    Py_ssize_t n = PyList_GET_SIZE(stamps);
    if (attr_ll(h, SL_H_HEAD, &head) < 0 ||
        attr_ll(h, SL_H_DURATION, &dur) < 0 ||
        attr_ll(h, SL_H_MAX, &max_samples) < 0)
        goto fall_back;
    if (n > 0) {
        if (list_ll(stamps, n - 1, &last) < 0)
            goto fall_back;
        if (stamp <= last || head < 0 || head >= n)
            goto fall_back;  /* not newer: the Python insert (bisect, replace) */
    }
    else if (head != 0)
        goto fall_back;
    if (PyList_Append(stamps, stamp_obj) < 0 || PyList_Append(samples, smp) < 0)
        goto done;  /* (out of memory) */
    n += 1;
    long long horizon;
    if (__builtin_sub_overflow(stamp, dur, &horizon))
        horizon = dur > 0 ? LLONG_MIN : LLONG_MAX;
    if (list_ll(stamps, (Py_ssize_t)head, &first) < 0)
        goto done;
    if (first < horizon) {
        long long second;
        if (list_ll(stamps, (Py_ssize_t)head + 1, &second) < 0)
            goto done;
        if (second >= horizon && n - head <= max_samples) {
            /* the oldest live sample leaves as this one arrives */
            PyObject *oldest = PyList_GET_ITEM(stamps, (Py_ssize_t)head);
            PyObject *from = get_slot(h, SL_H_DROPPED_FROM);
            if (from == NULL)
                goto done;
            int none = from == Py_None;
            Py_DECREF(from);
            if (set_slot(h, SL_H_DROPPED_BY, v_cache_duration) < 0 ||
                set_slot(h, SL_H_DROPPED_UNTIL, oldest) < 0 ||
                (none && set_slot(h, SL_H_DROPPED_FROM, oldest) < 0))
                goto done;
            head += 1;
            PyObject *hv = PyLong_FromLongLong(head);
            if (hv == NULL || set_slot(h, SL_H_HEAD, hv) < 0) {
                Py_XDECREF(hv);
                goto done;
            }
            Py_DECREF(hv);
            if (head >= COMPACT_MIN && head * COMPACT_RATIO >= n)
                res = call_method(h, s_compact);
            else
                res = Py_NewRef(Py_True);
            goto finish;
        }
        res = call_method(h, s_prune);
        goto finish;
    }
    res = n - head > max_samples ? call_method(h, s_prune) : Py_NewRef(Py_True);
finish:
    rc = res == NULL ? -1 : 1;
    Py_XDECREF(res);
    goto done;
fall_back:
    PyErr_Clear();
    rc = 0;
done:
    Py_DECREF(stamp_obj);
    Py_XDECREF(stamps);
    Py_XDECREF(samples);
    return rc;
}

PyObject *fg_append_sample(PyObject *Py_UNUSED(self), PyObject *const *args,
                           Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "append_sample(history, sample) takes 2 arguments");
        return NULL;
    }
    int rc = fg_append_one(args[0], args[1]);
    return rc < 0 ? NULL : PyBool_FromLong(rc);
}

/* ---------------------------------------------------------------- joint_samples
 * joint_samples(histories, cls, stamp, kind, parts) -> list: one new sample of class cls
 * (framegraph.history.JointSample) per history, each with that stamp (an int), kind and
 * its item of parts (as JointSample.__init__ sets them, whose steps these are), inserted:
 * by fg_append_one, else by the history's own insert. The caller checked every history
 * under the graph's lock, as framegraph._apply.add_joint_samples does. */
PyObject *fg_insert_joint_samples(PyObject *histories, PyTypeObject *cls, PyObject *stamp,
                                  PyObject *kind, PyObject *parts)
{
    Py_ssize_t n = PyList_GET_SIZE(histories);
    PyObject *out = PyList_New(n);
    if (out == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *smp = cls->tp_alloc(cls, 0);
        if (smp == NULL)
            goto fail;
        PyList_SET_ITEM(out, i, smp);
        if (set_slot(smp, SL_S_STAMP, stamp) < 0 ||
            set_slot(smp, SL_S_KIND, kind) < 0 ||
            set_slot(smp, SL_S_PARTS, PyList_GET_ITEM(parts, i)) < 0 ||
            set_slot(smp, SL_S_FLAT, Py_None) < 0 ||
            set_slot(smp, SL_S_NEXT, Py_None) < 0)
            goto fail;
        PyObject *h = PyList_GET_ITEM(histories, i);
        int rc = fg_append_one(h, smp);
        if (rc < 0)
            goto fail;
        if (rc == 0) {
            PyObject *r = PyObject_CallMethodOneArg(h, s_insert, smp);
            if (r == NULL)
                goto fail;
            Py_DECREF(r);
        }
    }
    return out;
fail:
    Py_DECREF(out);
    return NULL;
}

PyObject *fg_joint_samples(PyObject *Py_UNUSED(self), PyObject *const *args,
                           Py_ssize_t nargs)
{
    if (nargs != 5 || !PyList_CheckExact(args[0]) || !PyType_Check(args[1]) ||
        !PyLong_CheckExact(args[2]) || !PyList_CheckExact(args[4]) ||
        PyList_GET_SIZE(args[0]) != PyList_GET_SIZE(args[4])) {
        PyErr_SetString(PyExc_TypeError, "joint_samples(histories, cls, stamp, kind, parts): "
                        "two lists of one length, a type and an int");
        return NULL;
    }
    return fg_insert_joint_samples(args[0], (PyTypeObject *)args[1], args[2], args[3],
                                   args[4]);
}

int fg_append_init(void)
{
    s_insert = PyUnicode_InternFromString("insert");
    s_prune = PyUnicode_InternFromString("_prune");
    s_compact = PyUnicode_InternFromString("_compact");
    v_cache_duration = PyUnicode_InternFromString("cache_duration");
    return (s_insert && s_prune && s_compact && v_cache_duration) ? 0 : -1;
}
