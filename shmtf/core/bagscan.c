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

#include "bagload.h"
#include "writer_api.h"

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

/* ================================================================ Loader: the one-pass load
 *
 * Loader.feed iterates rosbags' message generator itself (no Python object per message besides
 * rosbags' own), bagload.c builds every frame's history, and Loader.write fills the segment of a
 * _core.Writer (through the API _core lends, writer_api.h) in one go. */

typedef struct {
    PyObject_HEAD bagload_t bl;
    int ready;
    PyObject *problems; /* [(static, bag_time_ns, why)], the first `listed` messages refused whole */
    Py_ssize_t listed;
    int64_t last_bag_time;
} LoaderObject;

static int Loader_init(LoaderObject *self, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"cache_time_ns", "listed", NULL};
    long long cache = 0;
    Py_ssize_t listed = 20;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "|Ln:Loader", kwlist, &cache, &listed)) return -1;
    if (self->ready) {
        PyErr_SetString(PyExc_RuntimeError, "Loader.__init__ called twice");
        return -1;
    }
    self->problems = PyList_New(0);
    if (!self->problems) return -1;
    if (bl_init(&self->bl, (int64_t)cache) < 0) {
        PyErr_NoMemory();
        return -1;
    }
    self->listed = listed;
    self->ready = 1;
    return 0;
}

static void Loader_dealloc(LoaderObject *self) {
    if (self->ready) bl_free(&self->bl);
    Py_XDECREF(self->problems);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int loader_ready(LoaderObject *self) {
    if (self->ready) return 1;
    PyErr_SetString(PyExc_ValueError, "Loader is not initialised or has been written");
    return 0;
}

static int note_problem(LoaderObject *self, int is_static, int64_t bag_time, const char *why) {
    if (PyList_GET_SIZE(self->problems) >= self->listed) return 0;
    PyObject *item = Py_BuildValue("(OLs)", is_static ? Py_True : Py_False, (long long)bag_time,
                                   why ? why : "malformed");
    if (!item) return -1;
    int rc = PyList_Append(self->problems, item);
    Py_DECREF(item);
    return rc;
}

/* One message's bytes into the load; -1 with an exception set. */
static int loader_add(LoaderObject *self, PyObject *data, int is_static, int64_t bag_time) {
    Py_buffer view;
    if (PyObject_GetBuffer(data, &view, PyBUF_SIMPLE) < 0) return -1;
    const char *why = NULL;
    long n = bl_add(&self->bl, view.buf, (size_t)view.len, is_static, &why);
    PyBuffer_Release(&view);
    self->last_bag_time = bag_time;
    if (n == -2) {
        PyErr_NoMemory();
        return -1;
    }
    if (n == -1) return note_problem(self, is_static, bag_time, why);
    return 0;
}

static PyObject *Loader_feed(LoaderObject *self, PyObject *args) {
    PyObject *messages, *statics;
    if (!PyArg_ParseTuple(args, "OO!:feed", &messages, &PyTuple_Type, &statics)) return NULL;
    if (!loader_ready(self)) return NULL;
    PyObject *it = PyObject_GetIter(messages);
    if (!it) return NULL;
    PyObject *item;
    Py_ssize_t n_static = PyTuple_GET_SIZE(statics);
    while ((item = PyIter_Next(it))) {
        if (!PyTuple_Check(item) || PyTuple_GET_SIZE(item) != 3) {
            Py_DECREF(item);
            Py_DECREF(it);
            PyErr_SetString(PyExc_TypeError, "feed: messages must be (connection, bag_time_ns, data)");
            return NULL;
        }
        PyObject *conn = PyTuple_GET_ITEM(item, 0);
        int is_static = 0;
        for (Py_ssize_t i = 0; i < n_static; i++)
            if (PyTuple_GET_ITEM(statics, i) == conn) is_static = 1;
        long long stamp = PyLong_AsLongLong(PyTuple_GET_ITEM(item, 1));
        int rc = stamp == -1 && PyErr_Occurred() ? -1
                                                 : loader_add(self, PyTuple_GET_ITEM(item, 2), is_static,
                                                              (int64_t)stamp);
        Py_DECREF(item);
        if (rc < 0) {
            Py_DECREF(it);
            return NULL;
        }
    }
    Py_DECREF(it);
    if (PyErr_Occurred()) return NULL; /* the generator raised: what came before is kept */
    Py_RETURN_NONE;
}

static PyObject *Loader_add(LoaderObject *self, PyObject *args) {
    PyObject *data;
    int is_static;
    long long bag_time;
    if (!PyArg_ParseTuple(args, "OpL:add", &data, &is_static, &bag_time)) return NULL;
    if (!loader_ready(self) || loader_add(self, data, is_static, (int64_t)bag_time) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *Loader_refuse(LoaderObject *self, PyObject *args) {
    int is_static;
    long long bag_time;
    const char *why;
    if (!PyArg_ParseTuple(args, "pLs:refuse", &is_static, &bag_time, &why)) return NULL;
    if (!loader_ready(self)) return NULL;
    bl_refuse_message(&self->bl);
    self->last_bag_time = (int64_t)bag_time;
    if (note_problem(self, is_static, (int64_t)bag_time, why) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *Loader_result(LoaderObject *self, PyObject *Py_UNUSED(ignored)) {
    if (!loader_ready(self)) return NULL;
    const bagload_t *bl = &self->bl;
    int any = bl->transforms > 0;
    const char *largest = bl->ring_needed ? bl->names[bl->largest].name : "";
    size_t largest_len = bl->ring_needed ? bl->names[bl->largest].len : 0;
    PyObject *rejected = PyDict_New();
    if (!rejected) return NULL;
    for (int r = 1; r < SHMTF_N_REASONS; r++) {
        PyObject *v = PyLong_FromUnsignedLongLong(bl->rejected[r]);
        if (!v || PyDict_SetItem(rejected, PyLong_FromLong(r), v) < 0) { /* small ints: cached */
            Py_XDECREF(v);
            Py_DECREF(rejected);
            return NULL;
        }
        Py_DECREF(v);
    }
    return Py_BuildValue(
        "{s:K,s:K,s:K,s:K,s:K,s:N,s:I,s:I,s:N,s:n,s:L,s:L,s:L,s:O}", "messages",
        (unsigned long long)bl->messages, "malformed", (unsigned long long)bl->malformed, "transforms",
        (unsigned long long)bl->transforms, "stored", (unsigned long long)bl->stored, "overwritten",
        (unsigned long long)bl->overwritten, "rejected", rejected, "frames", (unsigned)bl->n_frames,
        "ring_needed", (unsigned)bl->ring_needed, "largest_frame",
        PyUnicode_DecodeUTF8(largest, (Py_ssize_t)largest_len, "backslashreplace"), "max_name_bytes",
        (Py_ssize_t)bl->max_name, "min_stamp_ns", (long long)(any ? bl->min_stamp : 0), "max_stamp_ns",
        (long long)(any ? bl->max_stamp : 0), "last_bag_time_ns", (long long)self->last_bag_time,
        "problems", self->problems);
}

static const shmtf_writer_api_t *writer_api(void) {
    static const shmtf_writer_api_t *api;
    if (!api) {
        api = PyCapsule_Import(SHMTF_WRITER_API_CAPSULE, 0);
        if (api && api->version != SHMTF_WRITER_API_VERSION) {
            PyErr_Format(PyExc_ImportError, "shmtf._core lends writer API version %u, not %u",
                         api->version, SHMTF_WRITER_API_VERSION);
            api = NULL;
        }
    }
    return api;
}

static PyObject *Loader_write(LoaderObject *self, PyObject *args) {
    PyObject *writer;
    const char *auth;
    Py_ssize_t auth_len;
    if (!PyArg_ParseTuple(args, "Os#:write", &writer, &auth, &auth_len)) return NULL;
    if (!loader_ready(self)) return NULL;
    const shmtf_writer_api_t *api = writer_api();
    if (!api) return NULL;
    store_t *st = api->lock(writer);
    if (!st) {
        PyErr_SetString(PyExc_ValueError, "the writer has been released");
        return NULL;
    }
    const char *why = bl_write(&self->bl, st, auth, (size_t)auth_len, api->mono_ns());
    api->unlock(writer);
    if (why) {
        PyErr_SetString(PyExc_ValueError, why);
        return NULL;
    }
    PyObject *out = PyList_New(0);
    if (!out) return NULL;
    for (int r = 1; r < SHMTF_N_REASONS; r++) {
        const bl_refusal_t *f = &self->bl.first[r];
        if (!f->count) continue;
        PyObject *item = Py_BuildValue("(iy#y#IK)", r, f->child ? f->child : "", (Py_ssize_t)f->child_len,
                                       f->parent ? f->parent : "", (Py_ssize_t)f->parent_len,
                                       (unsigned)f->all_reasons, (unsigned long long)f->count);
        if (!item || PyList_Append(out, item) < 0) {
            Py_XDECREF(item);
            Py_DECREF(out);
            return NULL;
        }
        Py_DECREF(item);
    }
    return out;
}

static PyMethodDef Loader_methods[] = {
    {"feed", (PyCFunction)Loader_feed, METH_VARARGS,
     "feed(messages, static_connections): load every (connection, bag_time_ns, data) of an "
     "iterator (rosbags' messages()); a message of a connection in the tuple is static. An "
     "exception of the iterator propagates; what it yielded before stays loaded."},
    {"add", (PyCFunction)Loader_add, METH_VARARGS,
     "add(data, static, bag_time_ns): load one serialized TFMessage."},
    {"refuse", (PyCFunction)Loader_refuse, METH_VARARGS,
     "refuse(static, bag_time_ns, why): count a message refused whole before parsing."},
    {"result", (PyCFunction)Loader_result, METH_NOARGS,
     "result() -> dict: messages, malformed, transforms, stored, overwritten, rejected {reason: n}, "
     "frames, ring_needed, largest_frame, max_name_bytes, min_stamp_ns, max_stamp_ns, "
     "last_bag_time_ns, problems [(static, bag_time_ns, why)]."},
    {"write", (PyCFunction)Loader_write, METH_VARARGS,
     "write(writer, authority) -> [(reason, child, parent, all_reasons, count)]: fill a fresh "
     "segment's _core.Writer; the first refusal of each reason, for the log."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject LoaderType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf._bagscan.Loader",
    .tp_basicsize = sizeof(LoaderObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A recording's transforms, loaded in one pass with tf2's rules, then written to a "
              "segment at once (shmtf.bag).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Loader_init,
    .tp_dealloc = (destructor)Loader_dealloc,
    .tp_methods = Loader_methods,
};

static struct PyModuleDef bagscan_module = {
    PyModuleDef_HEAD_INIT, "shmtf._bagscan",
    "The first pass over a recording's TFMessages (counts for sizing a segment).", -1, NULL,
};

PyMODINIT_FUNC PyInit__bagscan(void) {
    if (PyType_Ready(&ScanType) < 0 || PyType_Ready(&LoaderType) < 0) return NULL;
    PyObject *m = PyModule_Create(&bagscan_module);
    if (!m) return NULL;
    Py_INCREF(&ScanType);
    if (PyModule_AddObject(m, "Scan", (PyObject *)&ScanType) < 0) {
        Py_DECREF(&ScanType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&LoaderType);
    if (PyModule_AddObject(m, "Loader", (PyObject *)&LoaderType) < 0) {
        Py_DECREF(&LoaderType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
