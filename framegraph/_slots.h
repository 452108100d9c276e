/* framegraph/_slots.h: what the parts of framegraph._speedups share.
 *
 * The direct reads and writes of the __slots__ of the classes the C code reads (Edge,
 * EdgeHistory, Sample and JointSample, Transform, Frame, records._LazyPath), bound once by bind_slots(kind, type)
 * at import (framegraph/history.py, framegraph/_topology.py): a slot of an object of
 * exactly a bound type is read at its offset, as CPython's own member descriptor does,
 * instead of through an attribute lookup (a type's MRO, a descriptor call: ~20x the
 * instructions); any other object, or a type never bound, goes through the attribute
 * of the slot's name. And the int64 conversions of stamps.
 *
 * _slots.c binds; _append.c (a history's appends), _walk.c (a static tree path),
 * _robot.c (a robot's joint state) and _speedups.c (the evaluator, the module) read. */
#ifndef FRAMEGRAPH_SLOTS_H
#define FRAMEGRAPH_SLOTS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <limits.h>

typedef struct {
    PyTypeObject *types[2];  /* a class and a subclass with no slots of its own */
    Py_ssize_t offset;
    PyObject *name;          /* the slot's name (interned), for the attribute fall-back */
} fg_slot;

enum { SL_EDGE_HISTORY, SL_H_STAMPS, SL_H_SAMPLES, SL_H_HEAD, SL_H_DURATION, SL_H_MAX,
       SL_H_DROPPED_BY, SL_H_DROPPED_UNTIL, SL_H_DROPPED_FROM, SL_S_STAMP, SL_S_TRANSFORM,
       SL_S_KIND, SL_S_PARTS, SL_S_FLAT, SL_S_NEXT, SL_T_KIND, SL_T_MATRIX, SL_T_DRIFT,
       SL_EDGE_STATIC, SL_E_PROJECTION, SL_E_ARRIVAL, SL_E_WALL, SL_F_NAME, SL_F_UP,
       SL_F_PARENT, SL_LP_A, SL_LP_B, SL_COUNT };

extern fg_slot fg_slots[SL_COUNT];

/* Slot `id` of o as a new reference (NULL with an exception if unset). */
static inline PyObject *get_slot(PyObject *o, int id)
{
    const fg_slot *sl = &fg_slots[id];
    PyTypeObject *t = Py_TYPE(o);
    if (t == sl->types[0] || t == sl->types[1]) {
        PyObject *v = *(PyObject **)((char *)o + sl->offset);
        if (v != NULL) {
            Py_INCREF(v);
            return v;
        }
    }
    return PyObject_GetAttr(o, sl->name);
}

static inline int set_slot(PyObject *o, int id, PyObject *v)
{
    const fg_slot *sl = &fg_slots[id];
    PyTypeObject *t = Py_TYPE(o);
    if (t == sl->types[0] || t == sl->types[1]) {
        PyObject **p = (PyObject **)((char *)o + sl->offset), *old = *p;
        Py_INCREF(v);
        *p = v;
        Py_XDECREF(old);
        return 0;
    }
    return PyObject_SetAttr(o, sl->name, v);
}

/* An int as a long long (int64 nanoseconds); -1 with an exception set. PyLong_AsLong
 * where a long has 64 bits: CPython 3.11's PyLong_AsLongLong converts an int of more
 * than one 30-bit digit (every epoch stamp) byte by byte, ~7x the instructions, and
 * the bisect of a lookup converts ~10 stamps per edge. */
static inline long long as_ll(PyObject *o)
{
#if LONG_MAX == LLONG_MAX
    return PyLong_AsLong(o);
#else
    return PyLong_AsLongLong(o);
#endif
}

static inline int item_ll(PyObject *o, long long *out)
{
    if (!PyLong_CheckExact(o)) {
        PyErr_SetString(PyExc_TypeError, "stamps must be int nanoseconds");
        return -1;
    }
    *out = as_ll(o);
    return (*out == -1 && PyErr_Occurred()) ? -1 : 0;
}

static inline int list_ll(PyObject *list, Py_ssize_t i, long long *out)
{
    return item_ll(PyList_GET_ITEM(list, i), out);
}

/* 4x4 float64 arrays (Transform._matrix, the `out` arrays): fg_read44 copies the first
 * n of the 16 doubles (row-major) of o into dst: 1 done, 0 o is not a C-contiguous 4x4
 * float64 array (nothing set), -1 an exception set. fg_write44 writes 16 doubles into o,
 * then with `freeze` makes o read-only (a numpy array's writeable flag): 0 done, -1 an
 * exception set (a ValueError naming the layout). Both read numpy's array
 * struct through numpy's own accessors (numpy/ndarraytypes.h: no C-API table needed)
 * when the module was built with numpy's headers (FG_NUMPY_HEADERS, see setup.py) and
 * o is exactly a numpy.ndarray; anything else goes through the buffer protocol (numpy's
 * builds a format string and mallocs at each call: ~50 ns a read, half a tree hop). */
int fg_read44(PyObject *o, double *dst, int n);
/* The 16 doubles of o in place when numpy's accessors can read them (see above), else
 * NULL (then fg_read44 reads them through the buffer protocol). */
const double *fg_array44(PyObject *o);
int fg_write44(PyObject *o, const double *src, int freeze);

/* _slots.c */
int fg_slots_init(void);
PyObject *fg_bind_slots(PyObject *self, PyObject *args);

/* _append.c */
int fg_append_init(void);
PyObject *fg_append_sample(PyObject *self, PyObject *const *args, Py_ssize_t nargs);
PyObject *fg_joint_samples(PyObject *self, PyObject *const *args, Py_ssize_t nargs);
/* A history's append of one sample: 1 appended; 0 Python must insert (nothing changed);
 * -1 an error is set. */
int fg_append_one(PyObject *history, PyObject *sample);
/* joint_samples' work: new samples of cls, one per history (a list) from the items of
 * parts (a list of the same length), inserted; the list of them (a new reference). */
PyObject *fg_insert_joint_samples(PyObject *histories, PyTypeObject *cls, PyObject *stamp,
                                  PyObject *kind, PyObject *parts);

/* _robot.c */
PyObject *fg_robot_write(PyObject *self, PyObject *const *args, Py_ssize_t nargs);

/* _walk.c */
PyObject *fg_walk_static(PyObject *self, PyObject *const *args, Py_ssize_t nargs);

#endif
