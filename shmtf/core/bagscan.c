/*
 * shmtf._bagscan: the first pass over a recording (shmtf.bag.load).
 *
 * A segment's capacities are fixed when it is created (docs/format.md), so a recording is loaded
 * in two passes: this one parses every serialized tf2_msgs/msg/TFMessage with the writer's own
 * CDR parser (cdr_parse_tfmessage) and counts, per frame name (one leading '/' stripped, as tf2
 * does), the dynamic and static transforms naming it as child, the frames named only as parents,
 * the longest name and the stamps' range. shmtf.bag.sizing turns that into capacities with which
 * the second pass (the writer's ingest path) neither prunes nor overwrites a sample. Nothing is
 * stored here and no Python object is made per transform.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "store.h"

typedef struct {
    char *name; /* NULL: empty slot */
    size_t len;
    uint64_t dynamic;
    uint64_t statics;
} entry_t;

typedef struct {
    PyObject_HEAD entry_t *slots;
    size_t mask;   /* capacity - 1, a power of two */
    size_t used;
    uint64_t messages, transforms, malformed;
    int64_t min_stamp, max_stamp;
    size_t max_name;
} ScanObject;

static uint64_t hash_bytes(const char *s, size_t n) {
    uint64_t h = 1469598103934665603ULL; /* FNV-1a */
    for (size_t i = 0; i < n; i++) h = (h ^ (uint8_t)s[i]) * 1099511628211ULL;
    return h;
}

static int grow(ScanObject *self) {
    size_t cap = (self->mask + 1) * 2;
    entry_t *slots = calloc(cap, sizeof *slots);
    if (!slots) return -1;
    for (size_t i = 0; i <= self->mask; i++) {
        entry_t *e = &self->slots[i];
        if (!e->name) continue;
        size_t j = hash_bytes(e->name, e->len) & (cap - 1);
        while (slots[j].name) j = (j + 1) & (cap - 1);
        slots[j] = *e;
    }
    free(self->slots);
    self->slots = slots;
    self->mask = cap - 1;
    return 0;
}

/* The entry of `name` (one leading '/' stripped), created with zero counts; NULL: out of memory. */
static entry_t *entry(ScanObject *self, const char *name, size_t len) {
    if (len && name[0] == '/') name++, len--;
    if ((self->used + 1) * 2 > self->mask + 1 && grow(self) < 0) return NULL;
    size_t j = hash_bytes(name, len) & self->mask;
    while (self->slots[j].name) {
        entry_t *e = &self->slots[j];
        if (e->len == len && memcmp(e->name, name, len) == 0) return e;
        j = (j + 1) & self->mask;
    }
    entry_t *e = &self->slots[j];
    e->name = malloc(len + 1);
    if (!e->name) return NULL;
    memcpy(e->name, name, len);
    e->name[len] = '\0';
    e->len = len;
    self->used++;
    if (len > self->max_name) self->max_name = len;
    return e;
}

static int Scan_init(ScanObject *self, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kw, ":Scan", kwlist)) return -1;
    if (self->slots) {
        PyErr_SetString(PyExc_RuntimeError, "Scan.__init__ called twice");
        return -1;
    }
    self->slots = calloc(64, sizeof *self->slots);
    if (!self->slots) {
        PyErr_NoMemory();
        return -1;
    }
    self->mask = 63;
    self->min_stamp = INT64_MAX;
    self->max_stamp = INT64_MIN;
    return 0;
}

static void Scan_dealloc(ScanObject *self) {
    if (self->slots)
        for (size_t i = 0; i <= self->mask; i++) free(self->slots[i].name);
    free(self->slots);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Scan_add(ScanObject *self, PyObject *args) {
    Py_buffer view;
    int is_static;
    if (!PyArg_ParseTuple(args, "y*p:add", &view, &is_static)) return NULL;
    if (!self->slots) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_ValueError, "Scan is not initialised");
        return NULL;
    }
    tf_in_t *tfs = NULL;
    const char *why = NULL;
    long n = cdr_parse_tfmessage(view.buf, (size_t)view.len, &tfs, &why);
    self->messages++;
    if (n < 0) {
        PyBuffer_Release(&view);
        self->malformed++;
        return PyUnicode_FromString(why ? why : "malformed");
    }
    for (long i = 0; i < n; i++) {
        const tf_in_t *t = &tfs[i];
        entry_t *parent = entry(self, t->parent, t->parent_len);
        entry_t *child = parent ? entry(self, t->child, t->child_len) : NULL;
        if (!child) {
            free(tfs);
            PyBuffer_Release(&view);
            return PyErr_NoMemory();
        }
        if (is_static)
            child->statics++;
        else
            child->dynamic++;
        if (t->stamp < self->min_stamp) self->min_stamp = t->stamp;
        if (t->stamp > self->max_stamp) self->max_stamp = t->stamp;
    }
    self->transforms += (uint64_t)n;
    free(tfs);
    PyBuffer_Release(&view);
    return PyLong_FromLong(n);
}

static PyObject *Scan_result(ScanObject *self, PyObject *Py_UNUSED(ignored)) {
    if (!self->slots) {
        PyErr_SetString(PyExc_ValueError, "Scan is not initialised");
        return NULL;
    }
    PyObject *frames = PyDict_New();
    if (!frames) return NULL;
    for (size_t i = 0; i <= self->mask; i++) {
        const entry_t *e = &self->slots[i];
        if (!e->name) continue;
        PyObject *key = PyUnicode_DecodeUTF8(e->name, (Py_ssize_t)e->len, "backslashreplace");
        PyObject *val = Py_BuildValue("(KK)", (unsigned long long)e->dynamic, (unsigned long long)e->statics);
        if (!key || !val || PyDict_SetItem(frames, key, val) < 0) {
            Py_XDECREF(key);
            Py_XDECREF(val);
            Py_DECREF(frames);
            return NULL;
        }
        Py_DECREF(key);
        Py_DECREF(val);
    }
    int any = self->transforms > 0;
    return Py_BuildValue("{s:N,s:K,s:K,s:K,s:n,s:L,s:L}", "frames", frames, "messages",
                         (unsigned long long)self->messages, "transforms",
                         (unsigned long long)self->transforms, "malformed",
                         (unsigned long long)self->malformed, "max_name_bytes", (Py_ssize_t)self->max_name,
                         "min_stamp_ns", (long long)(any ? self->min_stamp : 0), "max_stamp_ns",
                         (long long)(any ? self->max_stamp : 0));
}

static PyMethodDef Scan_methods[] = {
    {"add", (PyCFunction)Scan_add, METH_VARARGS,
     "add(data, static) -> int | str: count one serialized TFMessage; its transform count, or why "
     "it does not parse."},
    {"result", (PyCFunction)Scan_result, METH_NOARGS,
     "result() -> dict: frames {name: (dynamic, static)}, messages, transforms, malformed, "
     "max_name_bytes, min_stamp_ns, max_stamp_ns."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject ScanType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf._bagscan.Scan",
    .tp_basicsize = sizeof(ScanObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Counts of a recording's TFMessages, per frame: the first pass of shmtf.bag.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Scan_init,
    .tp_dealloc = (destructor)Scan_dealloc,
    .tp_methods = Scan_methods,
};

static struct PyModuleDef bagscan_module = {
    PyModuleDef_HEAD_INIT, "shmtf._bagscan",
    "The first pass over a recording's TFMessages (counts for sizing a segment).", -1, NULL,
};

PyMODINIT_FUNC PyInit__bagscan(void) {
    if (PyType_Ready(&ScanType) < 0) return NULL;
    PyObject *m = PyModule_Create(&bagscan_module);
    if (!m) return NULL;
    Py_INCREF(&ScanType);
    if (PyModule_AddObject(m, "Scan", (PyObject *)&ScanType) < 0) {
        Py_DECREF(&ScanType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
