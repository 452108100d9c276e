/* framegraph._speedups, part: binding the classes' slots (see _slots.h). */
#include "_slots.h"

#include <string.h>

#include "structmember.h"

#ifdef FG_NUMPY_HEADERS
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/ndarraytypes.h>

static PyTypeObject *ndarray_type;  /* numpy.ndarray (set by fg_slots_init) */

/* o's data when o is exactly a numpy.ndarray of 4x4 native float64, C-contiguous and
 * aligned (and writeable if asked), else NULL. */
static double *array44(PyObject *o, int writable)
{
    if (ndarray_type == NULL || Py_TYPE(o) != ndarray_type)
        return NULL;
    PyArrayObject *a = (PyArrayObject *)o;
    int need = NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED | (writable ? NPY_ARRAY_WRITEABLE : 0);
    if (PyArray_NDIM(a) != 2 || PyArray_DIMS(a)[0] != 4 || PyArray_DIMS(a)[1] != 4 ||
        (PyArray_FLAGS(a) & need) != need || PyArray_DESCR(a)->type_num != NPY_DOUBLE ||
        !PyArray_ISNOTSWAPPED(a))
        return NULL;
    return (double *)PyArray_DATA(a);
}
#endif

const double *fg_array44(PyObject *o)
{
#ifdef FG_NUMPY_HEADERS
    return array44(o, 0);
#else
    (void)o;
    return NULL;
#endif
}

int fg_read44(PyObject *o, double *dst, int n)
{
#ifdef FG_NUMPY_HEADERS
    const double *d = array44(o, 0);
    if (d != NULL) {
        memcpy(dst, d, (size_t)n * sizeof(double));
        return 1;
    }
#endif
    Py_buffer view;
    if (PyObject_GetBuffer(o, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    int ok = view.len == 16 * (Py_ssize_t)sizeof(double) && view.format != NULL &&
             view.format[0] == 'd' && view.format[1] == 0;
    if (ok)
        memcpy(dst, view.buf, (size_t)n * sizeof(double));
    PyBuffer_Release(&view);
    return ok;
}

int fg_write44(PyObject *o, const double *src, int freeze)
{
#ifdef FG_NUMPY_HEADERS
    double *d = array44(o, 1);
    if (d != NULL) {
        memcpy(d, src, 16 * sizeof(double));
        if (freeze)
            PyArray_CLEARFLAGS((PyArrayObject *)o, NPY_ARRAY_WRITEABLE);
        return 0;
    }
#endif
    Py_buffer view;
    if (PyObject_GetBuffer(o, &view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    if (view.len != 16 * (Py_ssize_t)sizeof(double) || view.itemsize != sizeof(double) ||
        view.format == NULL || view.format[0] != 'd' || view.format[1] != 0 ||
        (view.ndim != 2 && view.ndim != 1) || (view.ndim == 2 && view.shape[0] != 4)) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_ValueError, "out must hold 16 float64 values (a 4x4 array)");
        return -1;
    }
    memcpy(view.buf, src, 16 * sizeof(double));
    PyBuffer_Release(&view);
    if (!freeze)
        return 0;
    PyObject *flags = PyObject_GetAttrString(o, "flags");
    int rc = flags == NULL ? -1 : PyObject_SetAttrString(flags, "writeable", Py_False);
    Py_XDECREF(flags);
    return rc;
}

fg_slot fg_slots[SL_COUNT];

static const struct {
    const char *kind, *name;
} slot_names[SL_COUNT] = {
    {"edge", "history"}, {"history", "stamps"}, {"history", "samples"}, {"history", "head"},
    {"history", "cache_duration_ns"}, {"history", "max_samples"}, {"history", "dropped_by"},
    {"history", "dropped_until"}, {"history", "dropped_from"}, {"sample", "stamp"},
    {"sample", "transform"}, {"sample", "kind"}, {"sample", "_parts"}, {"sample", "_flat"},
    {"sample", "_next"},
    {"transform", "_kind"}, {"transform", "_matrix"}, {"transform", "_drift"},
    {"edge", "static"}, {"edge", "projection"}, {"edge", "last_arrival"},
    {"edge", "arrival_wall"}, {"frame", "name"}, {"frame", "up"}, {"frame", "parent"},
    {"lazypath", "a"}, {"lazypath", "b"},
};
/* The slots' names, interned, for the attribute fall-back of a type never bound. */
int fg_slots_init(void)
{
    for (int i = 0; i < SL_COUNT; i++) {
        fg_slots[i].name = PyUnicode_InternFromString(slot_names[i].name);
        if (fg_slots[i].name == NULL)
            return -1;
    }
#ifdef FG_NUMPY_HEADERS
    PyObject *np = PyImport_ImportModule("numpy");
    PyObject *t = np == NULL ? NULL : PyObject_GetAttrString(np, "ndarray");
    Py_XDECREF(np);
    if (t == NULL || !PyType_Check(t)) {
        Py_XDECREF(t);
        return -1;
    }
    ndarray_type = (PyTypeObject *)t;  /* (kept for the module's life) */
#endif
    return 0;
}

PyObject *fg_bind_slots(PyObject *Py_UNUSED(self), PyObject *args)
{
    const char *kind;
    PyObject *type;
    if (!PyArg_ParseTuple(args, "sO!:bind_slots", &kind, &PyType_Type, &type))
        return NULL;
    int found = 0;
    for (int i = 0; i < SL_COUNT; i++) {
        if (strcmp(slot_names[i].kind, kind) != 0)
            continue;
        /* the member descriptor of the class that declares the slot (a subclass may
         * put a property over it, as JointSample does over Sample.transform) */
        PyObject *mro = ((PyTypeObject *)type)->tp_mro, *d = NULL;
        for (Py_ssize_t j = 0; mro != NULL && j < PyTuple_GET_SIZE(mro) && d == NULL; j++) {
            PyObject *dict = ((PyTypeObject *)PyTuple_GET_ITEM(mro, j))->tp_dict;
            PyObject *v = dict ? PyDict_GetItemString(dict, slot_names[i].name) : NULL;
            if (v != NULL && Py_IS_TYPE(v, &PyMemberDescr_Type))
                d = Py_NewRef(v);
        }
        if (d == NULL) {
            PyErr_Format(PyExc_TypeError, "%s has no slot %s", ((PyTypeObject *)type)->tp_name,
                         slot_names[i].name);
            return NULL;
        }
        int ok = Py_IS_TYPE(d, &PyMemberDescr_Type) &&
                 ((PyMemberDescrObject *)d)->d_member->type == T_OBJECT_EX &&
                 !(((PyMemberDescrObject *)d)->d_member->flags & READONLY);
        Py_ssize_t offset = ok ? ((PyMemberDescrObject *)d)->d_member->offset : 0;
        Py_DECREF(d);
        if (!ok) {
            PyErr_Format(PyExc_TypeError, "%s.%s is not a writable __slots__ member",
                         ((PyTypeObject *)type)->tp_name, slot_names[i].name);
            return NULL;
        }
        /* a second type (a subclass) shares the first one's offset, else replaces it */
        int second = fg_slots[i].types[0] != NULL && fg_slots[i].offset == offset &&
                     fg_slots[i].types[0] != (PyTypeObject *)type;
        Py_INCREF(type);
        if (second) {
            Py_XDECREF((PyObject *)fg_slots[i].types[1]);
            fg_slots[i].types[1] = (PyTypeObject *)type;
        }
        else {
            Py_XDECREF((PyObject *)fg_slots[i].types[0]);
            Py_CLEAR(fg_slots[i].types[1]);
            fg_slots[i].types[0] = (PyTypeObject *)type;
            fg_slots[i].offset = offset;
        }
        found++;
    }
    if (!found) {
        PyErr_Format(PyExc_ValueError, "bind_slots: unknown kind %s", kind);
        return NULL;
    }
    Py_RETURN_NONE;
}
