/*
 * A ROS message built without its generated __init__: the one implementation, shared by the two
 * extension modules that build messages (shmtf._core's TransformStamped, shmtf._msgkernels'
 * PointStamped) and, through _msgkernels.blank, by shmtf/_msgfast.py's conversions.
 *
 * A generated constructor imports and builds every nested default and runs every setter's
 * checks, which costs more than the lookup behind the message; the builders fill every field
 * themselves with values of the right types. What an instance needs besides its fields is
 * `_check_fields` (rosidl, Jazzy): the value a default-constructed instance has, which rosidl
 * reads from ROS_PYTHON_CHECK_FIELDS when the message module is imported. A class without that
 * slot (before Jazzy) gets nothing.
 *
 * Header-only (static functions): each extension module compiles its own copy of this one text.
 */
#ifndef SHMTF_MSGBLANK_H
#define SHMTF_MSGBLANK_H

#include <Python.h>

/*
 * The _check_fields value a blank instance of message class `cls` gets: 1 with *out a new
 * reference (the value a default-constructed instance has), 0 with *out NULL when the class has
 * no such slot, -1 with an exception. Constructs one default instance of `cls`.
 */
static inline int msgblank_check_value(PyObject *cls, PyObject **out) {
    *out = NULL;
    PyObject *slots = PyObject_GetAttrString(cls, "__slots__");
    if (!slots) return -1;
    PyObject *name = PyUnicode_FromString("_check_fields");
    int has = name ? PySequence_Contains(slots, name) : -1;
    Py_XDECREF(name);
    Py_DECREF(slots);
    if (has <= 0) return has;
    PyObject *inst = PyObject_CallNoArgs(cls);
    if (!inst) return -1;
    *out = PyObject_GetAttrString(inst, "_check_fields");
    Py_DECREF(inst);
    return *out ? 1 : -1;
}

/* An instance of message class `t` without running its __init__, with `check` (a
 * msgblank_check_value, NULL: none) as its _check_fields; the caller sets every field. */
static inline PyObject *msgblank_new(PyTypeObject *t, PyObject *check, PyObject *check_name) {
    PyObject *o = t->tp_alloc(t, 0);
    if (o && check && PyObject_SetAttr(o, check_name, check) < 0) Py_CLEAR(o);
    return o;
}

#endif
