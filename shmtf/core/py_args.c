/*
 * shmtf._core: Python values coming in (stamps, lookup times: integer nanoseconds that a ROS
 * time can carry) and the core's statuses going out (the exception class and message of each).
 */
#include "py_core.h"

#include "timerange.h"

int parse_stamp(PyObject *o, int64_t *out, const char *what) {
    if (!PyLong_Check(o)) {
        if (PyFloat_Check(o))
            PyErr_Format(PyExc_TypeError,
                         "%s must be integer nanoseconds (or rclpy Time), not float %R: shmtf does not guess "
                         "whether a float means seconds or nanoseconds",
                         what, o);
        else
            PyErr_Format(PyExc_TypeError, "%s must be integer nanoseconds, not %.100s", what, Py_TYPE(o)->tp_name);
        return -1;
    }
    /* not PyLong_AsLongLong: for a multi-digit int (any stamp past 2^30 ns) CPython takes a slow
     * byte-array path there; this one reads the digits directly */
    int overflow;
    long long v = PyLong_AsLongLongAndOverflow(o, &overflow);
    if (overflow) {
        PyErr_Format(PyExc_OverflowError, "%s %R does not fit in 64-bit nanoseconds", what, o);
        return -1;
    }
    if (v == -1 && PyErr_Occurred()) return -1;
    *out = (int64_t)v;
    return 0;
}

/*
 * Stamps at the boundary (issue 12). The store and the lookups take only what a
 * builtin_interfaces/Time can carry (timerange.h), so that no stamp arithmetic in the core can
 * overflow and every answer converts to a message.
 */

/* A stamp the store is given: ValueError when out of range (int64 overflow included). */
int parse_store_stamp(PyObject *o, int64_t *out, const char *what) {
    if (parse_stamp(o, out, what) < 0) {
        if (!PyErr_ExceptionMatches(PyExc_OverflowError)) return -1;
        PyErr_Clear();
    } else if (stamp_in_range(*out)) {
        return 0;
    }
    PyErr_Format(PyExc_ValueError, "%s %R is out of range: %s", what, o, STAMP_RANGE_TEXT);
    return -1;
}

/* The message tf2's kind of error carries for a lookup time out of range, as a new str. */
static PyObject *time_range_message(const char *what, PyObject *shown) {
    return PyUnicode_FromFormat("Invalid argument %s %S passed to lookupTransform - %s", what, shown,
                                STAMP_RANGE_TEXT);
}

/* A lookup time: E_InvalidArgument (a TransformException, as tf2 would raise) when out of range. */
int raise_time_range(const char *what, int64_t t) {
    PyObject *v = PyLong_FromLongLong(t);
    PyObject *m = v ? time_range_message(what, v) : NULL;
    Py_XDECREF(v);
    if (m) {
        PyErr_SetObject(E_InvalidArgument, m);
        Py_DECREF(m);
    }
    return -1;
}

/*
 * A lookup time from Python. Returns 0 with *out set; 1 when the time is an int a ROS stamp
 * cannot carry, with *msg the tf2-style message (a new str) if msg is given, or else
 * E_InvalidArgument raised; -1 on any other error (TypeError for a float, ...).
 */
int parse_lookup_time(PyObject *o, int64_t *out, const char *what, PyObject **msg) {
    if (parse_stamp(o, out, what) < 0) {
        if (!PyErr_ExceptionMatches(PyExc_OverflowError)) return -1;
        PyErr_Clear();
    } else if (stamp_in_range(*out)) {
        return 0;
    }
    PyObject *shown = PyNumber_Long(o); /* an int (subclass): no Python code for exact int */
    if (!shown) return -1;
    PyObject *m = time_range_message(what, shown);
    Py_DECREF(shown);
    if (!m) return -1;
    if (msg) {
        *msg = m;
    } else {
        PyErr_SetObject(E_InvalidArgument, m);
        Py_DECREF(m);
        return -1;
    }
    return 1;
}

/* The exception class of a core status (shmtf.h). */
PyObject *status_class(int status) {
    switch (status) {
    case SHMTF_E_LOOKUP: return E_Lookup;
    case SHMTF_E_CONNECTIVITY: return E_Connectivity;
    case SHMTF_E_EXTRAPOLATION: return E_Extrapolation;
    case SHMTF_E_INVALID_ARGUMENT: return E_InvalidArgument;
    case SHMTF_E_CONTENDED: return E_Contended;
    case SHMTF_E_SUPERSEDED: return E_Superseded;
    case SHMTF_E_VERSION: return E_Version;
    case SHMTF_E_NO_MEMORY: return PyExc_MemoryError;
    default: return E_Corrupt;
    }
}

/* A core text as a new str (NULL with MemoryError if it ran out of memory). */
PyObject *sb_unicode(strbuf_t *b) {
    if (b->oom) return PyErr_NoMemory();
    return PyUnicode_DecodeUTF8(b->p ? b->p : "", (Py_ssize_t)b->len, "surrogatepass");
}

/* Raise a core status with the message in b; frees b. */
void raise_text(int status, strbuf_t *b) {
    PyObject *m = sb_unicode(b);
    sb_free(b);
    if (m) {
        PyErr_SetObject(status_class(status), m);
        Py_DECREF(m);
    }
}
