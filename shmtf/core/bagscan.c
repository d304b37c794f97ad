/*
 * shmtf._bagscan: loading a recording (shmtf.bag.load) in one pass.
 *
 * The Python face of shmtf/core/bagload.c: Loader.feed takes rosbags' message generator and
 * hands each serialized tf2_msgs/msg/TFMessage to the bulk load, which parses it with the
 * writer's own CDR parser and applies store_set's checks and tf2's insert rules to every frame's
 * history in process memory; Loader.result says what the recording needs (frames, the longest
 * history, the longest name, the stamps' range) for shmtf.bag.sizing; Loader.write fills the
 * segment of a _core.Writer created with those capacities. No Python object is made per
 * transform.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>

#include "bagload.h"
#include "writer_api.h"

/* ================================================================ Loader: the one-pass load
 *
 * Loader.feed iterates rosbags' message generator itself (no Python object per message besides
 * rosbags' own), bagload.c builds every frame's history, and Loader.write fills the segment of a
 * _core.Writer (through the API _core lends, writer_api.h) in one go. */

typedef struct {
    PyObject_HEAD bagload_t bl;
    int ready;
    int written; /* the histories went into a segment (and their memory with them) */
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
    if (!self->ready) {
        PyErr_SetString(PyExc_ValueError, "Loader is not initialised");
        return 0;
    }
    return 1;
}

/* Ready, and its histories not yet written (a written Loader holds none). */
static int loader_open(LoaderObject *self) {
    if (!loader_ready(self)) return 0;
    if (self->written) {
        PyErr_SetString(PyExc_ValueError, "Loader has been written to a segment: make a new one");
        return 0;
    }
    return 1;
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

/*
 * Loader.feed runs in two threads: this one takes messages from the Python iterator (rosbags,
 * which needs the GIL) while a worker parses and applies the previous batch with bagload.c (no
 * Python at all), so on a machine with a core to spare the two halves of the load overlap. The
 * batches are applied one after another, in bag order; the worker touches nothing but the
 * bagload_t and the batch it was handed, and the exporting objects of a batch's buffers stay
 * alive (their Py_buffer holds them) until this thread has seen it done.
 */
#define FEED_BATCH 1024

typedef struct {
    Py_buffer view;
    int is_static;
    int64_t bag_time;
    long n;          /* bl_add's result */
    const char *why; /* for a malformed message (a static string of the parser) */
} feed_job_t;

typedef struct {
    feed_job_t jobs[FEED_BATCH];
    int n;
} feed_batch_t;

typedef struct {
    bagload_t *bl;
    pthread_mutex_t mu;
    pthread_cond_t cv;
    feed_batch_t *pending; /* handed to the worker, not yet applied */
    int quit;
    int out_of_memory;
} feed_worker_t;

static void apply_batch(bagload_t *bl, feed_batch_t *b, int *out_of_memory) {
    for (int i = 0; i < b->n; i++) {
        feed_job_t *j = &b->jobs[i];
        j->why = NULL;
        j->n = *out_of_memory ? -2 : bl_add(bl, j->view.buf, (size_t)j->view.len, j->is_static, &j->why);
        if (j->n == -2) *out_of_memory = 1;
    }
}

static void *feed_worker(void *arg) {
    feed_worker_t *w = arg;
    pthread_mutex_lock(&w->mu);
    for (;;) {
        while (!w->pending && !w->quit) pthread_cond_wait(&w->cv, &w->mu);
        if (!w->pending) break; /* quit, with nothing left */
        feed_batch_t *b = w->pending;
        pthread_mutex_unlock(&w->mu);
        apply_batch(w->bl, b, &w->out_of_memory);
        pthread_mutex_lock(&w->mu);
        w->pending = NULL;
        pthread_cond_broadcast(&w->cv);
    }
    pthread_mutex_unlock(&w->mu);
    return NULL;
}

/* Wait (without the GIL) until the worker has applied what it was handed. */
static void feed_wait_idle(feed_worker_t *w) {
    Py_BEGIN_ALLOW_THREADS
    pthread_mutex_lock(&w->mu);
    while (w->pending) pthread_cond_wait(&w->cv, &w->mu);
    pthread_mutex_unlock(&w->mu);
    Py_END_ALLOW_THREADS
}

static void feed_submit(feed_worker_t *w, feed_batch_t *b) {
    pthread_mutex_lock(&w->mu);
    w->pending = b;
    pthread_cond_broadcast(&w->cv);
    pthread_mutex_unlock(&w->mu);
}

/* After the worker applied b: note its refused messages, let go of its buffers. -1: an error. */
static int feed_settle(LoaderObject *self, feed_batch_t *b) {
    int rc = 0;
    for (int i = 0; i < b->n; i++) {
        feed_job_t *j = &b->jobs[i];
        if (j->n == -1 && rc == 0 && note_problem(self, j->is_static, j->bag_time, j->why) < 0) rc = -1;
        if (j->n != -2) self->last_bag_time = j->bag_time;
        PyBuffer_Release(&j->view);
    }
    b->n = 0;
    return rc;
}

/* Fill b from the iterator: 1 full, 0 the iterator ended (b may hold some), -1 an error (b holds
 * what came before it). */
static int feed_fill(PyObject *it, PyObject *statics, feed_batch_t *b) {
    Py_ssize_t n_static = PyTuple_GET_SIZE(statics);
    while (b->n < FEED_BATCH) {
        PyObject *item = PyIter_Next(it);
        if (!item) return PyErr_Occurred() ? -1 : 0;
        if (!PyTuple_Check(item) || PyTuple_GET_SIZE(item) != 3) {
            Py_DECREF(item);
            PyErr_SetString(PyExc_TypeError, "feed: messages must be (connection, bag_time_ns, data)");
            return -1;
        }
        feed_job_t *j = &b->jobs[b->n];
        PyObject *conn = PyTuple_GET_ITEM(item, 0);
        j->is_static = 0;
        for (Py_ssize_t i = 0; i < n_static; i++)
            if (PyTuple_GET_ITEM(statics, i) == conn) j->is_static = 1;
        long long stamp = PyLong_AsLongLong(PyTuple_GET_ITEM(item, 1));
        int bad = (stamp == -1 && PyErr_Occurred()) ||
                  PyObject_GetBuffer(PyTuple_GET_ITEM(item, 2), &j->view, PyBUF_SIMPLE) < 0;
        Py_DECREF(item);
        if (bad) return -1;
        j->bag_time = (int64_t)stamp;
        b->n++;
    }
    return 1;
}

static PyObject *Loader_feed(LoaderObject *self, PyObject *args) {
    PyObject *messages, *statics;
    if (!PyArg_ParseTuple(args, "OO!:feed", &messages, &PyTuple_Type, &statics)) return NULL;
    if (!loader_open(self)) return NULL;
    PyObject *it = PyObject_GetIter(messages);
    if (!it) return NULL;
    feed_batch_t *batches = calloc(2, sizeof *batches);
    feed_worker_t w = {.bl = &self->bl};
    pthread_t thread;
    int threaded = 0;
    if (batches && pthread_mutex_init(&w.mu, NULL) == 0) {
        if (pthread_cond_init(&w.cv, NULL) == 0) {
            threaded = pthread_create(&thread, NULL, feed_worker, &w) == 0;
            if (!threaded) pthread_cond_destroy(&w.cv);
        }
        if (!threaded) pthread_mutex_destroy(&w.mu);
    }
    if (!batches) {
        Py_DECREF(it);
        return PyErr_NoMemory();
    }
    feed_batch_t *cur = &batches[0], *prev = NULL;
    PyObject *etype = NULL, *evalue = NULL, *etb = NULL; /* the iterator's error, held to the end */
    int rc, failed = 0;
    do {
        rc = feed_fill(it, statics, cur);
        if (rc < 0) PyErr_Fetch(&etype, &evalue, &etb); /* what came before it still loads */
        if (!threaded) {
            apply_batch(&self->bl, cur, &w.out_of_memory);
        } else {
            feed_wait_idle(&w); /* the previous batch is applied; its results are visible */
            if (prev && feed_settle(self, prev) < 0) failed = 1;
            prev = NULL;
            if (cur->n) {
                feed_submit(&w, cur);
                prev = cur;
                cur = cur == &batches[0] ? &batches[1] : &batches[0];
            }
        }
        if (cur->n && feed_settle(self, cur) < 0) failed = 1; /* unthreaded: applied above */
        if (w.out_of_memory) failed = 1; /* read after feed_wait_idle, or in this thread */
    } while (rc == 1 && !failed);
    if (threaded) {
        feed_wait_idle(&w);
        if (prev && feed_settle(self, prev) < 0) failed = 1;
        pthread_mutex_lock(&w.mu);
        w.quit = 1;
        pthread_cond_broadcast(&w.cv);
        pthread_mutex_unlock(&w.mu);
        Py_BEGIN_ALLOW_THREADS
        pthread_join(thread, NULL);
        Py_END_ALLOW_THREADS
        pthread_cond_destroy(&w.cv);
        pthread_mutex_destroy(&w.mu);
    }
    free(batches);
    Py_DECREF(it);
    if (etype) {
        PyErr_Clear();
        PyErr_Restore(etype, evalue, etb);
        return NULL;
    }
    if (w.out_of_memory) return PyErr_NoMemory();
    if (failed) return NULL;
    Py_RETURN_NONE;
}

static PyObject *Loader_add(LoaderObject *self, PyObject *args) {
    PyObject *data;
    int is_static;
    long long bag_time;
    if (!PyArg_ParseTuple(args, "OpL:add", &data, &is_static, &bag_time)) return NULL;
    if (!loader_open(self) || loader_add(self, data, is_static, (int64_t)bag_time) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *Loader_refuse(LoaderObject *self, PyObject *args) {
    int is_static;
    long long bag_time;
    const char *why;
    if (!PyArg_ParseTuple(args, "pLs:refuse", &is_static, &bag_time, &why)) return NULL;
    if (!loader_open(self)) return NULL;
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
    if (!loader_open(self)) return NULL;
    const shmtf_writer_api_t *api = writer_api();
    if (!api) return NULL;
    store_t *st = api->lock(writer);
    if (!st) {
        PyErr_SetString(PyExc_ValueError, "the writer has been released");
        return NULL;
    }
    const char *why = bl_write(&self->bl, st, auth, (size_t)auth_len, api->mono_ns());
    api->unlock(writer);
    self->written = 1; /* even a failed write may have freed histories */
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
    "Loading a recording's TFMessages in one pass (shmtf.bag).", -1, NULL,
};

PyMODINIT_FUNC PyInit__bagscan(void) {
    if (PyType_Ready(&LoaderType) < 0) return NULL;
    PyObject *m = PyModule_Create(&bagscan_module);
    if (!m) return NULL;
    Py_INCREF(&LoaderType);
    if (PyModule_AddObject(m, "Loader", (PyObject *)&LoaderType) < 0) {
        Py_DECREF(&LoaderType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
