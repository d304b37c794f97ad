/*
 * shmtf._core.Writer: the single writer's inserts into a formatted segment, serialised by a
 * mutex with the C take loop of shmtf._rclloop, to which it lends writer_api.h's API.
 */
#include "py_core.h"

#include <pthread.h>
#include <stdlib.h>
#include <time.h>

#include "store.h"
#include "writer_api.h"

static uint64_t mono_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

typedef struct {
    PyObject_HEAD
    Py_buffer view;
    int has_view;
    store_t st;
    /* Serialises every use of `st` and `view`: Python's calls (under the GIL) and the C take loop
     * of shmtf._rclloop (without it) may store from two threads; the seqlocks need one writer. */
    pthread_mutex_t mu;
    int mu_ready;
} WriterObject;

/* Lock the writer: every method of this file that touches the segment runs between these. */
static void writer_lock(WriterObject *w) { pthread_mutex_lock(&w->mu); }
static void writer_unlock(WriterObject *w) { pthread_mutex_unlock(&w->mu); }

/* Writer(buffer): built aside and put in place whole, as Reader's (a failed __init__ changes
 * nothing; a second one lets go of the first buffer and name index), the swap under the
 * writer's lock (the C take loop may be storing into the first). */
static int writer_init(WriterObject *w, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"buffer", NULL};
    PyObject *buf;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O", kwlist, &buf)) return -1;
    if (!w->mu_ready) {
        if (pthread_mutex_init(&w->mu, NULL) != 0) {
            PyErr_SetString(PyExc_OSError, "cannot initialise the writer's mutex");
            return -1;
        }
        w->mu_ready = 1;
    }
    Py_buffer view;
    if (PyObject_GetBuffer(buf, &view, PyBUF_WRITABLE) < 0) return -1;
    store_t st = {.hash = NULL};
    const char *why = store_open(&st, view.buf, (uint64_t)view.len);
    if (why) {
        PyErr_Format(E_Corrupt, "cannot write this segment: %s", why);
        store_release(&st);
        PyBuffer_Release(&view);
        return -1;
    }
    writer_lock(w);
    Py_buffer old_view = w->view;
    int had_view = w->has_view;
    store_release(&w->st);
    w->st = st;
    w->view = view;
    w->has_view = 1;
    writer_unlock(w);
    if (had_view) PyBuffer_Release(&old_view);
    return 0;
}

static void writer_dealloc(WriterObject *w) {
    store_release(&w->st);
    if (w->has_view) PyBuffer_Release(&w->view);
    if (w->mu_ready) pthread_mutex_destroy(&w->mu);
    Py_TYPE(w)->tp_free((PyObject *)w);
}

/* An authority (the publisher's name): str only, stored as UTF-8, so every reader can decode it. */
static const char *writer_authority(PyObject *o, Py_ssize_t *len) {
    if (!PyUnicode_Check(o)) {
        PyErr_Format(PyExc_TypeError, "authority must be str, not %.100s", Py_TYPE(o)->tp_name);
        return NULL;
    }
    const char *s = PyUnicode_AsUTF8AndSize(o, len); /* fails on a lone surrogate: not UTF-8 */
    if (!s) {
        PyErr_Clear();
        PyErr_SetString(PyExc_ValueError, "authority must be text that UTF-8 can encode");
    }
    return s;
}

/* A frame name for the store: str only (non-UTF-8 bytes could make every reader refuse it). */
static const char *writer_name_arg(PyObject *o, Py_ssize_t *len, const char *what) {
    if (!PyUnicode_Check(o)) {
        PyErr_Format(PyExc_TypeError, "%s must be str, not %.100s", what, Py_TYPE(o)->tp_name);
        return NULL;
    }
    return PyUnicode_AsUTF8AndSize(o, len);
}

static int writer_ok(WriterObject *w) {
    if (!w->has_view) {
        PyErr_SetString(PyExc_ValueError, "writer is released");
        return -1;
    }
    return 0;
}

static PyObject *writer_set_transform(WriterObject *w, PyObject *const *args, Py_ssize_t nargs) {
    /* (parent, child, stamp, tx, ty, tz, qx, qy, qz, qw, static, authority) */
    if (nargs != 12) {
        PyErr_SetString(PyExc_TypeError, "set_transform takes 12 arguments");
        return NULL;
    }
    if (writer_ok(w) < 0) return NULL;
    tf_in_t in;
    Py_ssize_t pl, cl, al;
    in.parent = writer_name_arg(args[0], &pl, "parent frame id");
    if (!in.parent) return NULL;
    in.child = writer_name_arg(args[1], &cl, "child frame id");
    if (!in.child) return NULL;
    in.parent_len = (size_t)pl;
    in.child_len = (size_t)cl;
    if (parse_store_stamp(args[2], &in.stamp, "stamp_ns") < 0) return NULL;
    for (int i = 0; i < 3; i++) {
        in.t[i] = PyFloat_AsDouble(args[3 + i]);
        if (in.t[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    for (int i = 0; i < 4; i++) {
        in.q[i] = PyFloat_AsDouble(args[6 + i]);
        if (in.q[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    int is_static = PyObject_IsTrue(args[10]);
    if (is_static < 0) return NULL;
    const char *auth = writer_authority(args[11], &al);
    if (!auth) return NULL;
    uint32_t all;
    writer_lock(w);
    if (!w->has_view) {
        writer_unlock(w);
        (void)writer_ok(w); /* sets the "released" error */
        return NULL;
    }
    uint32_t word = ld32(w->st.seg.base + H_NOTIFY);
    int reason = store_set(&w->st, &in, is_static, auth, (size_t)al, mono_ns(), &all);
    if (ld32(w->st.seg.base + H_NOTIFY) != word) ingest_notify(&w->st); /* it moved: wake */
    writer_unlock(w);
    return Py_BuildValue("(iI)", reason, all);
}

/* The rejections of one ingest_cdr call, collected under the writer's lock and turned into
 * Python tuples after it (the strings point into the caller's buffer). */
typedef struct {
    int reason;
    uint32_t all;
    tf_in_t t;
} reject_t;
typedef struct {
    reject_t *v;
    size_t n, cap;
    int oom;
} rejects_t;

static void collect_reject(void *ctx, int reason, uint32_t all, const tf_in_t *t) {
    rejects_t *r = ctx;
    if (r->n == r->cap) {
        size_t cap = r->cap ? 2 * r->cap : 8;
        reject_t *v = realloc(r->v, cap * sizeof *v);
        if (!v) {
            r->oom = 1;
            return;
        }
        r->v = v;
        r->cap = cap;
    }
    r->v[r->n++] = (reject_t){.reason = reason, .all = all, .t = *t};
}

/* ingest_cdr(data, static, authority, rejects: list) -> stored count; rejects gets (reason, child, parent, all) */
static PyObject *writer_ingest_cdr(WriterObject *w, PyObject *args) {
    Py_buffer data;
    int is_static;
    const char *auth;
    Py_ssize_t al;
    PyObject *rejects, *auth_o;
    if (!PyArg_ParseTuple(args, "y*pOO!", &data, &is_static, &auth_o, &PyList_Type, &rejects)) return NULL;
    if (writer_ok(w) < 0 || !(auth = writer_authority(auth_o, &al))) {
        PyBuffer_Release(&data);
        return NULL;
    }
    rejects_t rj = {0};
    const char *why = NULL;
    writer_lock(w);
    if (!w->has_view) {
        writer_unlock(w);
        PyBuffer_Release(&data);
        (void)writer_ok(w); /* sets the "released" error */
        return NULL;
    }
    long stored = ingest_cdr_message(&w->st, data.buf, (size_t)data.len, is_static, auth, (size_t)al, mono_ns(),
                                     collect_reject, &rj, &why);
    writer_unlock(w);
    PyObject *result = NULL;
    if (stored < 0) {
        PyErr_Format(E_Malformed, "malformed TFMessage (%zd bytes): %s", data.len, why);
        goto out;
    }
    for (size_t i = 0; i < rj.n; i++) {
        const tf_in_t *t = &rj.v[i].t;
        PyObject *tup = Py_BuildValue("(is#s#I)", rj.v[i].reason, t->child, (Py_ssize_t)t->child_len, t->parent,
                                      (Py_ssize_t)t->parent_len, rj.v[i].all);
        if (!tup) { /* not UTF-8: report the bytes */
            PyErr_Clear();
            tup = Py_BuildValue("(iy#y#I)", rj.v[i].reason, t->child, (Py_ssize_t)t->child_len, t->parent,
                                (Py_ssize_t)t->parent_len, rj.v[i].all);
        }
        if (!tup || PyList_Append(rejects, tup) < 0) {
            Py_XDECREF(tup);
            goto out;
        }
        Py_DECREF(tup);
    }
    result = PyLong_FromLong(stored);
out:
    free(rj.v);
    PyBuffer_Release(&data);
    return result;
}

static PyObject *writer_count_message(WriterObject *w, PyObject *unused) {
    (void)unused;
    writer_lock(w);
    if (w->has_view) st64(w->st.seg.base + H_MESSAGES, ld64(w->st.seg.base + H_MESSAGES) + 1);
    writer_unlock(w);
    if (writer_ok(w) < 0) return NULL;
    Py_RETURN_NONE;
}

/* Count a transform refused before it reached the core (by reason code), as store_set would. */
static PyObject *writer_reject(WriterObject *w, PyObject *arg) {
    long reason = PyLong_AsLong(arg);
    if (reason == -1 && PyErr_Occurred()) return NULL;
    if (reason <= R_STORED || reason >= SHMTF_N_REASONS) {
        PyErr_Format(PyExc_ValueError, "no rejection reason %ld", reason);
        return NULL;
    }
    writer_lock(w);
    if (w->has_view) store_count(&w->st, (int)reason);
    writer_unlock(w);
    if (writer_ok(w) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *writer_clear(WriterObject *w, PyObject *unused) {
    (void)unused;
    writer_lock(w);
    if (w->has_view) {
        store_clear(&w->st);
        ingest_notify(&w->st);
    }
    writer_unlock(w);
    if (writer_ok(w) < 0) return NULL;
    Py_RETURN_NONE;
}

/* The writer's ROS time, its clock kind and the heartbeat (the caller holds the writer's lock). */
static void api_heartbeat(store_t *st, int64_t ros_now, uint32_t clock_kind) {
    uint8_t *b = st->seg.base;
    st64(b + H_WRITER_TIME_NS, (uint64_t)ros_now);
    st32(b + H_CLOCK_KIND, clock_kind);
    st64_rel(b + H_HEARTBEAT_NS, mono_ns());
}

static PyObject *writer_heartbeat(WriterObject *w, PyObject *args) {
    PyObject *now_o;
    int64_t ros_now;
    unsigned int clock_kind;
    if (!PyArg_ParseTuple(args, "OI", &now_o, &clock_kind)) return NULL;
    if (parse_store_stamp(now_o, &ros_now, "writer_time_ns") < 0) return NULL; /* readers quote it as a time */
    writer_lock(w);
    if (w->has_view) api_heartbeat(&w->st, ros_now, clock_kind);
    writer_unlock(w);
    if (writer_ok(w) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *writer_set_state(WriterObject *w, PyObject *arg) {
    unsigned long s = PyLong_AsUnsignedLong(arg);
    if (PyErr_Occurred()) return NULL;
    writer_lock(w);
    if (w->has_view) {
        st32_rel(w->st.seg.base + H_STATE, (uint32_t)s);
        notify_bump(w->st.seg.base); /* waiting readers see the writer close */
    }
    writer_unlock(w);
    if (writer_ok(w) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *writer_release(WriterObject *w, PyObject *unused) {
    (void)unused;
    writer_lock(w);
    if (w->has_view) {
        PyBuffer_Release(&w->view);
        w->has_view = 0;
    }
    writer_unlock(w);
    Py_RETURN_NONE;
}

static PyObject *writer_header(WriterObject *w, PyObject *unused) {
    (void)unused;
    if (writer_ok(w) < 0) return NULL;
    writer_lock(w);
    PyObject *h = w->has_view ? header_dict(w->st.seg.base) : NULL;
    writer_unlock(w);
    if (!h && !PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "writer is released");
    return h;
}

/* _hold(seconds): keep the writer's lock that long, the GIL released (tests: a stuck store). */
static PyObject *writer_hold(WriterObject *w, PyObject *arg) {
    double sec = PyFloat_AsDouble(arg);
    if (sec == -1.0 && PyErr_Occurred()) return NULL;
    struct timespec ts = {.tv_sec = (time_t)sec, .tv_nsec = (long)((sec - (double)(time_t)sec) * 1e9)};
    Py_BEGIN_ALLOW_THREADS;
    writer_lock(w);
    nanosleep(&ts, NULL);
    writer_unlock(w);
    Py_END_ALLOW_THREADS;
    Py_RETURN_NONE;
}

static PyMethodDef writer_methods[] = {
    {"_hold", (PyCFunction)writer_hold, METH_O, "_hold(seconds): hold the writer's lock (tests)"},
    {"set_transform", (PyCFunction)(void (*)(void))writer_set_transform, METH_FASTCALL,
     "set_transform(parent, child, stamp, tx, ty, tz, qx, qy, qz, qw, static, authority) -> (reason, all)"},
    {"ingest_cdr", (PyCFunction)writer_ingest_cdr, METH_VARARGS,
     "ingest_cdr(data, static, authority, rejects) -> stored"},
    {"count_message", (PyCFunction)writer_count_message, METH_NOARGS, NULL},
    {"reject", (PyCFunction)writer_reject, METH_O, "reject(reason): count a transform refused before the core"},
    {"clear", (PyCFunction)writer_clear, METH_NOARGS, NULL},
    {"heartbeat", (PyCFunction)writer_heartbeat, METH_VARARGS, "heartbeat(writer_time_ns, clock_kind)"},
    {"set_state", (PyCFunction)writer_set_state, METH_O, NULL},
    {"header", (PyCFunction)writer_header, METH_NOARGS, NULL},
    {"release", (PyCFunction)writer_release, METH_NOARGS, NULL},
    {NULL}};

PyTypeObject WriterType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf._core.Writer",
    .tp_basicsize = sizeof(WriterObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Writer(buffer): the single writer of a formatted segment.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)writer_init,
    .tp_dealloc = (destructor)writer_dealloc,
    .tp_methods = writer_methods,
};

/* The API lent to shmtf._rclloop (writer_api.h). */
static store_t *api_lock(void *obj) {
    WriterObject *w = obj;
    writer_lock(w);
    if (!w->has_view) {
        writer_unlock(w);
        return NULL;
    }
    return &w->st;
}
static void api_unlock(void *obj) { writer_unlock((WriterObject *)obj); }
static const shmtf_writer_api_t WRITER_API = {
    .version = SHMTF_WRITER_API_VERSION,
    .lock = api_lock,
    .unlock = api_unlock,
    .ingest = ingest_cdr_message,
    .mono_ns = mono_ns,
    .heartbeat = api_heartbeat,
};

PyObject *writer_api_capsule(void) { return PyCapsule_New((void *)&WRITER_API, SHMTF_WRITER_API_CAPSULE, NULL); }
