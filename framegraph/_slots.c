/* framegraph._speedups, part: binding the classes' slots (see _slots.h). */
#include "_slots.h"

#include <string.h>

#include "structmember.h"

fg_slot fg_slots[SL_COUNT];

static const struct {
    const char *kind, *name;
} slot_names[SL_COUNT] = {
    {"edge", "history"}, {"history", "stamps"}, {"history", "samples"}, {"history", "head"},
    {"history", "cache_duration_ns"}, {"history", "max_samples"}, {"history", "dropped_by"},
    {"history", "dropped_until"}, {"history", "dropped_from"}, {"sample", "stamp"},
    {"sample", "transform"}, {"sample", "kind"}, {"sample", "_parts"}, {"sample", "_flat"},
    {"sample", "_next"},
    {"transform", "_kind"}, {"transform", "_matrix"},
};
/* The slots' names, interned, for the attribute fall-back of a type never bound. */
int fg_slots_init(void)
{
    for (int i = 0; i < SL_COUNT; i++) {
        fg_slots[i].name = PyUnicode_InternFromString(slot_names[i].name);
        if (fg_slots[i].name == NULL)
            return -1;
    }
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
