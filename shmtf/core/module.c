/*
 * shmtf._core: the Python face of the C core.
 *
 *   Transform  a looked-up transform (numpy views on demand)
 *   Reader     lookups over a read-only mapping
 *   Writer     the single writer's inserts
 *
 * Exceptions are the classes of shmtf.errors, fetched at import, so that C and
 * Python raise the same types.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <numpy/arrayobject.h>
#include <structmember.h>
#include <float.h>
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <time.h>

#include "batch.h"
#include "lookup.h"
#include "names.h"
#include "query.h"
#include "store.h"
#include "text.h"
#include "tfmath.h"
#include "timerange.h"
#include "writer_api.h"
#include "py_trust.h"

static PyObject *E_Lookup, *E_Connectivity, *E_Extrapolation, *E_InvalidArgument, *E_Corrupt,
    *E_Contended, *E_Superseded, *E_Version, *E_Malformed;

static const char *const REASON_NAMES[SHMTF_N_REASONS] = {
    "stored", "TF_SELF_TRANSFORM", "TF_NO_CHILD_FRAME_ID", "TF_NO_FRAME_ID", "TF_NAN_INPUT",
    "TF_DENORMALIZED_QUATERNION", "TF_OLD_DATA", "TF_FRAME_CAPACITY", "TF_NAME_TOO_LONG", "TF_DUPLICATE",
    "TF_MALFORMED_MESSAGE", "TF_RING_FULL", "TF_INVALID_NAME", "reserved_13", "reserved_14", "reserved_15"};

static uint64_t mono_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static int parse_stamp(PyObject *o, int64_t *out, const char *what) {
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
static int parse_store_stamp(PyObject *o, int64_t *out, const char *what) {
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
static int raise_time_range(const char *what, int64_t t) {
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
static int parse_lookup_time(PyObject *o, int64_t *out, const char *what, PyObject **msg) {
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

/* ================================================================ Transform */

typedef struct {
    PyObject_HEAD
    double t[3];
    double q[4];
    int64_t stamp;
    PyObject *frame_id;
    PyObject *child_frame_id;
    PyObject *t_arr, *q_arr;
} TransformObject;

static PyTypeObject TransformType;

static PyObject *transform_new_from(const xform_t *x, int64_t stamp, PyObject *frame_id, PyObject *child) {
    TransformObject *o = PyObject_New(TransformObject, &TransformType);
    if (!o) return NULL;
    memcpy(o->t, x->t, sizeof o->t);
    memcpy(o->q, x->q, sizeof o->q);
    o->stamp = stamp;
    Py_INCREF(frame_id);
    o->frame_id = frame_id;
    Py_INCREF(child);
    o->child_frame_id = child;
    o->t_arr = o->q_arr = NULL;
    return (PyObject *)o;
}

static void transform_dealloc(TransformObject *o) {
    Py_XDECREF(o->frame_id);
    Py_XDECREF(o->child_frame_id);
    Py_XDECREF(o->t_arr);
    Py_XDECREF(o->q_arr);
    PyObject_Free(o);
}

static int read_doubles(PyObject *seq, double *out, Py_ssize_t n, const char *what) {
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have %zd elements", what, n);
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static PyObject *transform_tp_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"translation", "rotation", "stamp_ns", "frame_id", "child_frame_id", NULL};
    PyObject *tr, *rot, *stamp_o = NULL, *fid = NULL, *cid = NULL;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "OO|OUU", kwlist, &tr, &rot, &stamp_o, &fid, &cid)) return NULL;
    (void)type;
    xform_t x;
    int64_t stamp = 0;
    if (read_doubles(tr, x.t, 3, "translation") < 0 || read_doubles(rot, x.q, 4, "rotation") < 0) return NULL;
    if (stamp_o && parse_stamp(stamp_o, &stamp, "stamp_ns") < 0) return NULL;
    PyObject *empty = PyUnicode_FromString("");
    PyObject *res = transform_new_from(&x, stamp, fid ? fid : empty, cid ? cid : empty);
    Py_DECREF(empty);
    return res;
}

static PyObject *vec_array(const double *v, npy_intp n) {
    PyObject *a = PyArray_SimpleNew(1, &n, NPY_FLOAT64);
    if (a) memcpy(PyArray_DATA((PyArrayObject *)a), v, (size_t)n * sizeof(double));
    return a;
}

static PyObject *transform_translation(TransformObject *o, void *c) {
    (void)c;
    if (!o->t_arr && !(o->t_arr = vec_array(o->t, 3))) return NULL;
    Py_INCREF(o->t_arr);
    return o->t_arr;
}
static PyObject *transform_rotation(TransformObject *o, void *c) {
    (void)c;
    if (!o->q_arr && !(o->q_arr = vec_array(o->q, 4))) return NULL;
    Py_INCREF(o->q_arr);
    return o->q_arr;
}
static PyObject *transform_stamp(TransformObject *o, void *c) {
    (void)c;
    return PyLong_FromLongLong(o->stamp);
}
static PyObject *transform_frame_id(TransformObject *o, void *c) {
    (void)c;
    Py_INCREF(o->frame_id);
    return o->frame_id;
}
static PyObject *transform_child(TransformObject *o, void *c) {
    (void)c;
    Py_INCREF(o->child_frame_id);
    return o->child_frame_id;
}

static PyObject *transform_as_matrix(TransformObject *o, PyObject *unused) {
    (void)unused;
    xform_t x;
    xform_from_tq(&x, o->t, o->q);
    npy_intp dims[2] = {4, 4};
    PyObject *a = PyArray_ZEROS(2, dims, NPY_FLOAT64, 0);
    if (!a) return NULL;
    double *d = PyArray_DATA((PyArrayObject *)a);
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) d[i * 4 + j] = x.m[i * 3 + j];
        d[i * 4 + 3] = o->t[i];
    }
    d[15] = 1.0;
    return a;
}

static PyObject *transform_repr(TransformObject *o) {
    char buf[512];
    snprintf(buf, sizeof buf, "translation=[%.9g, %.9g, %.9g], rotation=[%.9g, %.9g, %.9g, %.9g], stamp_ns=%lld",
             o->t[0], o->t[1], o->t[2], o->q[0], o->q[1], o->q[2], o->q[3], (long long)o->stamp);
    return PyUnicode_FromFormat("Transform(frame_id=%R, child_frame_id=%R, %s)", o->frame_id, o->child_frame_id,
                                buf);
}

static PyObject *transform_reduce(TransformObject *o, PyObject *unused) {
    (void)unused;
    return Py_BuildValue("O((ddd)(dddd)LOO)", (PyObject *)Py_TYPE(o), o->t[0], o->t[1], o->t[2], o->q[0], o->q[1],
                         o->q[2], o->q[3], (long long)o->stamp, o->frame_id, o->child_frame_id);
}

static PyGetSetDef transform_getset[] = {
    {"translation", (getter)transform_translation, NULL, "(3,) float64: x, y, z in metres", NULL},
    {"rotation", (getter)transform_rotation, NULL, "(4,) float64 unit quaternion x, y, z, w", NULL},
    {"stamp_ns", (getter)transform_stamp, NULL, "time of the transform, integer nanoseconds", NULL},
    {"frame_id", (getter)transform_frame_id, NULL, "target frame: the frame the result maps points into", NULL},
    {"child_frame_id", (getter)transform_child, NULL, "source frame: the frame the points are given in", NULL},
    {NULL}};

static PyMethodDef transform_methods[] = {
    {"as_matrix", (PyCFunction)transform_as_matrix, METH_NOARGS,
     "4x4 homogeneous matrix that maps points in child_frame_id into frame_id."},
    {"__reduce__", (PyCFunction)transform_reduce, METH_NOARGS, NULL},
    {NULL}};

static PyTypeObject TransformType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf.Transform",
    .tp_basicsize = sizeof(TransformObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A rigid transform from child_frame_id (source) into frame_id (target) at stamp_ns.\n\n"
              "Transform(translation, rotation, stamp_ns=0, frame_id='', child_frame_id='')",
    .tp_new = transform_tp_new,
    .tp_dealloc = (destructor)transform_dealloc,
    .tp_repr = (reprfunc)transform_repr,
    .tp_getset = transform_getset,
    .tp_methods = transform_methods,
};

/* ================================================================ Reader */

#define NAME_CACHE 8 /* a power of two */

typedef struct {
    PyObject_HEAD
    Py_buffer view;
    int has_view;
    seg_t seg;
    PyObject *names; /* dict: name -> id */
    PyObject *ids;   /* list: id - 1 -> name */
    shmtf_names_t cnames; /* the core's copy of the names (names.h): texts are built from it */
    walk_ctx_t ctx;  /* cursors kept across scalar lookups (used under the GIL only) */
    /* The batch kernel's buffers, kept across calls (a fresh 100 kB+ allocation is a fresh
     * mmap, paid again in page faults); one thread at a time owns them, others allocate. */
    batch_plan_t *plan;
    atomic_int plan_busy;
    /* Name -> id for the last names looked up, keyed by the str object (held): a node passes
     * the same strings again and again. Ids of a reader never change (names only get added). */
    PyObject *nc_name[NAME_CACHE];
    uint32_t nc_id[NAME_CACHE];
    /* Local transforms: set on a reader of a Buffer's private store, the shared segment it is
     * answered together with (see "Overlay" below); NULL for a plain reader. */
    struct overlay *ov;
    /* For a Buffer's private store: born[L] is how many shared frames there were when local
     * frame L was allocated (note_frames), which orders local frames among the shared ones. */
    uint32_t *born;
    uint32_t born_n;
} ReaderObject;

/* Overlay (defined below): name and id resolution across the local and the shared segment. */
static PyTypeObject ReaderType;
static long overlay_find(ReaderObject *r, PyObject *name);
static const char *overlay_name(ReaderObject *r, uint32_t id);
/* The name of a raw id read from this reader's own segment (inspection: frames, samples). */
static const char *own_name(ReaderObject *r, uint32_t id);
static int overlay_sync(ReaderObject *r);
static PyObject *overlay_all_frames(ReaderObject *r);
static void overlay_free(ReaderObject *r);
static void reader_walk_init(ReaderObject *r, walk_ctx_t *ctx, walk_ctx_t *lctx);

/* The exception class of a core status (shmtf.h). */
static PyObject *status_class(int status) {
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
static PyObject *sb_unicode(strbuf_t *b) {
    if (b->oom) return PyErr_NoMemory();
    return PyUnicode_DecodeUTF8(b->p ? b->p : "", (Py_ssize_t)b->len, "surrogatepass");
}

/* Raise a core status with the message in b; frees b. */
static void raise_text(int status, strbuf_t *b) {
    PyObject *m = sb_unicode(b);
    sb_free(b);
    if (m) {
        PyErr_SetObject(status_class(status), m);
        Py_DECREF(m);
    }
}

/* Bring the core's name table `t` of `seg` up to date (names.c checks every name), and add the
 * new names to `names` (str -> id) and `ids` (id order) as interned strs. */
static int names_sync(shmtf_names_t *t, const seg_t *seg, PyObject *names, PyObject *ids) {
    char why[160];
    int rc = ntab_refresh(t, seg, why, sizeof why);
    /* the names the core took (even if it stopped at a bad one) become interned strs */
    for (uint32_t id = (uint32_t)PyList_GET_SIZE(ids) + 1; id <= t->count; id++) {
        size_t n;
        const char *s = ntab_get(t, id, &n);
        PyObject *name = PyUnicode_DecodeUTF8(s, (Py_ssize_t)n, "strict");
        if (!name) return -1;
        PyUnicode_InternInPlace(&name); /* the dict then matches a caller's literal by identity */
        PyObject *idv = PyLong_FromUnsignedLong(id);
        int err = idv ? PyDict_SetItem(names, name, idv) : -1;
        if (err == 0) err = PyList_Append(ids, name);
        Py_XDECREF(idv);
        Py_DECREF(name);
        if (err < 0) return -1;
    }
    if (rc != SHMTF_OK) {
        PyErr_SetString(rc == SHMTF_E_NO_MEMORY ? PyExc_MemoryError : E_Corrupt, why);
        return -1;
    }
    return 0;
}

static int reader_refresh(ReaderObject *r) {
    if (!r->has_view) { /* released by Python code that ran inside a call (a finalizer) */
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return -1;
    }
    return names_sync(&r->cnames, &r->seg, r->names, r->ids);
}

/* frame id of a name, 0 if unknown, -1 on error */
static long reader_find(ReaderObject *r, PyObject *name) {
    if (!PyUnicode_CheckExact(name)) {
        /* A str subclass's __hash__ or __eq__ is Python code, which could release this reader
         * and unmap the segment under the caller: the dict is searched with an exact copy. */
        if (!PyUnicode_Check(name)) {
            PyErr_Format(PyExc_TypeError, "frame names must be str, not %.100s", Py_TYPE(name)->tp_name);
            return -1;
        }
        PyObject *copy = PyUnicode_FromObject(name); /* copies a subclass; runs no Python code */
        if (!copy) return -1;
        long id = reader_find(r, copy);
        Py_DECREF(copy);
        return id;
    }
    if (r->ov) return overlay_find(r, name);
    PyObject *v = PyDict_GetItemWithError(r->names, name);
    if (!v) {
        if (PyErr_Occurred()) return -1;
        if (reader_refresh(r) < 0) return -1;
        v = PyDict_GetItemWithError(r->names, name);
        if (!v) return PyErr_Occurred() ? -1 : 0;
    }
    return PyLong_AsLong(v);
}

static const char *reader_name(ReaderObject *r, uint32_t id) {
    if (r->ov) return overlay_name(r, id);
    if (id > r->cnames.count && reader_refresh(r) < 0) PyErr_Clear();
    return ntab_get(&r->cnames, id, NULL);
}

static int reader_check_state(ReaderObject *r) {
    if (!r->has_view) {
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return -1;
    }
    if (ld32(r->seg.base + H_STATE) == STATE_SUPERSEDED) {
        PyErr_SetString(E_Superseded, "the segment was replaced by a newer writer");
        return -1;
    }
    if (r->ov) return overlay_sync(r);
    return 0;
}

/* tf2 BufferCore::validateFrameId; returns the id, or 0 with an exception set */
static uint32_t validate_frame(ReaderObject *r, PyObject *name, const char *arg) {
    unsigned slot = (unsigned)((uintptr_t)name >> 4) & (NAME_CACHE - 1);
    if (r->nc_name[slot] == name) return r->nc_id[slot]; /* validated and found before */
    if (!PyUnicode_Check(name)) {
        PyErr_Format(PyExc_TypeError, "%s must be str, not %.100s", arg, Py_TYPE(name)->tp_name);
        return 0;
    }
    Py_ssize_t n = PyUnicode_GET_LENGTH(name);
    if (n == 0) {
        strbuf_t b;
        sb_init(&b);
        text_invalid_empty(&b, arg);
        raise_text(SHMTF_E_INVALID_ARGUMENT, &b);
        return 0;
    }
    long id = PyUnicode_READ_CHAR(name, 0) == '/' ? 0 : reader_find(r, name);
    if (id < 0) return 0;
    if (id == 0) {
        PyObject *u = PyUnicode_AsEncodedString(name, "utf-8", "surrogatepass");
        if (!u) return 0;
        strbuf_t b;
        sb_init(&b);
        int slash = PyUnicode_READ_CHAR(name, 0) == '/';
        if (slash)
            text_invalid_slash(&b, PyBytes_AS_STRING(u), (size_t)PyBytes_GET_SIZE(u), arg);
        else
            text_unknown_frame(&b, PyBytes_AS_STRING(u), (size_t)PyBytes_GET_SIZE(u), arg);
        Py_DECREF(u);
        raise_text(slash ? SHMTF_E_INVALID_ARGUMENT : SHMTF_E_LOOKUP, &b);
        return 0;
    }
    if (PyUnicode_CheckExact(name)) { /* a subclass's last reference could run a __del__ later */
        Py_INCREF(name);
        Py_XSETREF(r->nc_name[slot], name);
        r->nc_id[slot] = (uint32_t)id;
    }
    return (uint32_t)id;
}

/* The tf2 message for a failed walk (text.h), as a new str; exception class in *cls. */
/* Names for the core's messages through a Buffer's overlay (frames of both segments). */
static const char *overlay_namer_name(void *ctx, uint32_t id, size_t *len) {
    const char *s = overlay_name(ctx, id);
    if (len) *len = strlen(s);
    return s;
}

static int overlay_namer_all(void *ctx, strbuf_t *out) {
    PyObject *all = overlay_all_frames(ctx);
    Py_ssize_t n;
    const char *s = all ? PyUnicode_AsUTF8AndSize(all, &n) : NULL;
    if (!s) {
        Py_XDECREF(all);
        PyErr_Clear();
        return SHMTF_E_NO_MEMORY;
    }
    sb_putn(out, s, (size_t)n);
    Py_DECREF(all);
    return SHMTF_OK;
}

static PyObject *walk_message(ReaderObject *r, const walk_err_t *e, uint32_t target, uint32_t source,
                              PyObject **cls) {
    strbuf_t b;
    sb_init(&b);
    int status;
    if (r->ov) {
        text_namer_t nm = {overlay_namer_name, overlay_namer_all, r};
        status = text_walk_error_named(&b, &nm, e, target, source);
    } else {
        status = text_walk_error(&b, &r->seg, &r->cnames, e, target, source);
    }
    *cls = status_class(status);
    PyObject *m = sb_unicode(&b);
    sb_free(&b);
    return m;
}

static void raise_walk(ReaderObject *r, const walk_err_t *e, uint32_t target, uint32_t source) {
    PyObject *cls = NULL;
    PyObject *m = walk_message(r, e, target, source, &cls);
    if (m) {
        PyErr_SetObject(cls, m);
        Py_DECREF(m);
    }
}

static void reader_install(ReaderObject *r, Py_buffer *view, const seg_t *seg, PyObject *names, PyObject *ids,
                           shmtf_names_t *cnames);

/*
 * Reader(buffer). Everything is built aside first and put in place only once it is whole, so a
 * failed __init__ leaves the reader as it was (unusable if it never opened, else unchanged), and
 * a second one lets go of the first buffer, names and name cache. Nothing here runs Python code
 * between putting the new state in place and releasing the old.
 */
static int reader_init(ReaderObject *r, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"buffer", NULL};
    PyObject *buf;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O", kwlist, &buf)) return -1;
    Py_buffer view;
    if (PyObject_GetBuffer(buf, &view, PyBUF_SIMPLE) < 0) return -1;
    seg_t seg;
    uint32_t version = 0;
    const char *why = seg_validate(&seg, view.buf, (uint64_t)view.len, &version);
    PyObject *names = NULL, *ids = NULL;
    shmtf_names_t cnames;
    ntab_init(&cnames);
    if (why) {
        if (why == SEG_ERR_VERSION)
            PyErr_Format(E_Version, "segment has format version %u; this shmtf reads version %u", version,
                         SHMTF_FORMAT_VERSION);
        else
            PyErr_Format(E_Corrupt, "not a usable shmtf segment: %s", why);
        goto fail;
    }
    names = PyDict_New();
    ids = PyList_New(0);
    if (!names || !ids || names_sync(&cnames, &seg, names, ids) < 0) goto fail;
    reader_install(r, &view, &seg, names, ids, &cnames);
    return 0;
fail:
    ntab_free(&cnames);
    Py_XDECREF(names);
    Py_XDECREF(ids);
    PyBuffer_Release(&view);
    return -1;
}

/* Put a whole new state in place (taking over the references), then drop the old one. */
static void reader_install(ReaderObject *r, Py_buffer *view, const seg_t *seg, PyObject *names, PyObject *ids,
                           shmtf_names_t *cnames) {
    Py_buffer old_view = r->view;
    shmtf_names_t old_cnames = r->cnames;
    int had_view = r->has_view;
    PyObject *old_names = r->names, *old_ids = r->ids, *old_nc[NAME_CACHE];
    r->view = *view;
    r->has_view = 1;
    r->seg = *seg;
    r->names = names;
    r->ids = ids;
    r->cnames = *cnames; /* the reader owns the table now */
    walk_ctx_init(&r->ctx, &r->seg); /* the cursors described the old segment */
    overlay_free(r);                 /* as did an overlay's translation tables (set_shared again) */
    free(r->born);                   /* and the frames' birth order */
    r->born = NULL;
    r->born_n = 0;
    for (int i = 0; i < NAME_CACHE; i++) {  /* and so did the cached ids */
        old_nc[i] = r->nc_name[i];
        r->nc_name[i] = NULL;
        r->nc_id[i] = 0;
    }
    if (had_view) PyBuffer_Release(&old_view);
    ntab_free(&old_cnames);
    Py_XDECREF(old_names);
    Py_XDECREF(old_ids);
    for (int i = 0; i < NAME_CACHE; i++) Py_XDECREF(old_nc[i]);
}

static void reader_dealloc(ReaderObject *r) {
    overlay_free(r);
    free(r->born);
    for (int i = 0; i < NAME_CACHE; i++) Py_XDECREF(r->nc_name[i]);
    q_plan_free(&r->plan);
    ntab_free(&r->cnames);
    if (r->has_view) PyBuffer_Release(&r->view);
    Py_XDECREF(r->names);
    Py_XDECREF(r->ids);
    Py_TYPE(r)->tp_free((PyObject *)r);
}

static PyObject *reader_release(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (r->has_view) {
        PyBuffer_Release(&r->view);
        r->has_view = 0;
    }
    Py_RETURN_NONE;
}

/* A stamp read from the segment that no writer stores (damage): its frame is corrupt. */
static int raise_stamp_corrupt(ReaderObject *r, uint32_t id, int64_t stamp) {
    PyErr_Format(E_Corrupt, "corrupt segment: frame '%s' (id %u) holds the stamp %lld, which a ROS time cannot carry",
                 reader_name(r, id), id, (long long)stamp);
    return -1;
}

/* The stamp tf2 gives an identity lookup (target == source): at time 0, the frame's latest. */
static int identity_time(ReaderObject *r, PyObject *frame, int64_t time, int64_t *out) {
    *out = time;
    if (time != 0) return 0;
    long id = reader_find(r, frame);
    if (id < 0) return -1;
    walk_ctx_t ctx, lctx;
    reader_walk_init(r, &ctx, &lctx);
    *out = q_identity_time(&ctx, (uint32_t)id, time);
    if (!stamp_in_range(*out)) return raise_stamp_corrupt(r, (uint32_t)id, *out);
    return 0;
}

/* Whether two frame names are the same string (pointers and lengths first: the common case). */
static int same_name(PyObject *a, PyObject *b) {
    if (a == b) return PyUnicode_Check(a);
    if (!PyUnicode_Check(a) || !PyUnicode_Check(b) || PyUnicode_GET_LENGTH(a) != PyUnicode_GET_LENGTH(b)) return 0;
    return PyUnicode_Compare(a, b) == 0;
}

/* Identity lookups (target == source) short-circuit before validation, as in tf2. */
static PyObject *identity_result(ReaderObject *r, PyObject *frame, int64_t time) {
    xform_t x;
    xform_identity(&x);
    int64_t stamp;
    if (identity_time(r, frame, time, &stamp) < 0) return NULL;
    return transform_new_from(&x, stamp, frame, frame);
}

static int lookup_one(ReaderObject *r, walk_ctx_t *ctx, PyObject *target, PyObject *source, int64_t time,
                      xform_t *out, int64_t *time_out) {
    uint32_t tid = validate_frame(r, target, "lookupTransform argument target_frame");
    if (!tid) return -1;
    uint32_t sid = validate_frame(r, source, "lookupTransform argument source_frame");
    if (!sid) return -1;
    walk_err_t err;
    if (shmtf_lookup(ctx, tid, sid, time, out, time_out, &err) != WALK_OK) {
        raise_walk(r, &err, tid, sid);
        return -1;
    }
    if (time == 0 && !stamp_in_range(*time_out)) { /* a stamp no writer stores: damage */
        PyErr_Format(E_Corrupt, "corrupt segment: the latest common time of '%s' and '%s' is %lld ns, which a "
                     "ROS time cannot carry", reader_name(r, tid), reader_name(r, sid), (long long)*time_out);
        return -1;
    }
    return 0;
}

/* lookup(target, source, time) once the time is known; the reader's state is checked by the caller. */
static PyObject *lookup_at(ReaderObject *r, PyObject *target, PyObject *source, int64_t time) {
    if (!stamp_in_range(time)) { /* BufferBase's fast path comes straight here */
        raise_time_range("time", time);
        return NULL;
    }
    if (same_name(target, source)) return identity_result(r, target, time);
    walk_ctx_refresh(&r->ctx);
    xform_t x;
    int64_t t_out;
    if (lookup_one(r, &r->ctx, target, source, time, &x, &t_out) < 0) return NULL;
    return transform_new_from(&x, t_out, target, source);
}

static PyObject *reader_lookup(ReaderObject *r, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "lookup(target_frame, source_frame, time_ns)");
        return NULL;
    }
    int64_t time;
    if (reader_check_state(r) < 0 || parse_lookup_time(args[2], &time, "time", NULL) != 0) return NULL;
    return lookup_at(r, args[0], args[1], time);
}

/* tf2 lookupTransform(target, target_time, source, source_time, fixed) */
static PyObject *reader_lookup_full(ReaderObject *r, PyObject *args) {
    PyObject *target, *tt_o, *source, *st_o, *fixed;
    if (!PyArg_ParseTuple(args, "OOOOO", &target, &tt_o, &source, &st_o, &fixed)) return NULL;
    int64_t tt, st;
    if (reader_check_state(r) < 0 || parse_lookup_time(tt_o, &tt, "target_time", NULL) != 0 ||
        parse_lookup_time(st_o, &st, "source_time", NULL) != 0)
        return NULL;
    uint32_t tid, sid, fid;
    if (!(tid = validate_frame(r, target, "lookupTransform argument target_frame")) ||
        !(sid = validate_frame(r, source, "lookupTransform argument source_frame")) ||
        !(fid = validate_frame(r, fixed, "lookupTransform argument fixed_frame")))
        return NULL;
    walk_ctx_t ctx, lctx;
    reader_walk_init(r, &ctx, &lctx);
    xform_t out;
    int64_t stamp;
    q_err_t e;
    if (q_lookup_full(&ctx, tid, tt, sid, st, fid, PyUnicode_Compare(fixed, source) == 0,
                      PyUnicode_Compare(target, fixed) == 0, &out, &stamp, &e) != WALK_OK) {
        raise_walk(r, &e.err, e.target, e.source);
        return NULL;
    }
    if (!stamp_in_range(stamp)) { /* a latest stamp read back from a damaged segment */
        raise_stamp_corrupt(r, tid, stamp);
        return NULL;
    }
    return transform_new_from(&out, stamp, target, source);
}

/* tf2's frame checks for canTransform: the id, or 0 and the message tf2 puts in error_msg. */
static uint32_t validate_quiet(ReaderObject *r, PyObject *name, const char *arg, PyObject **msg) {
    const char *why = NULL;
    long id = 0;
    if (PyUnicode_GET_LENGTH(name) == 0) {
        why = TEXT_WHY_EMPTY;
    } else if (PyUnicode_READ_CHAR(name, 0) == '/') {
        why = TEXT_WHY_SLASH;
    } else {
        id = reader_find(r, name);
        if (id < 0) return 0;
        if (id == 0) why = TEXT_WHY_UNKNOWN;
    }
    if (why) {
        PyObject *u = PyUnicode_AsEncodedString(name, "utf-8", "surrogatepass");
        if (!u) return 0;
        strbuf_t b;
        sb_init(&b);
        text_can_invalid(&b, PyBytes_AS_STRING(u), (size_t)PyBytes_GET_SIZE(u), arg, why);
        Py_DECREF(u);
        *msg = sb_unicode(&b);
        sb_free(&b);
    }
    return (uint32_t)id;
}

/* tf2 canTransformInternal for two valid ids: (ok, message) as a new tuple, NULL on error. */
static PyObject *can_walk(ReaderObject *r, uint32_t tid, uint32_t sid, int64_t time) {
    if (tid == sid) return Py_BuildValue("(Os)", Py_True, "");
    walk_ctx_t ctx, lctx;
    reader_walk_init(r, &ctx, &lctx);
    xform_t x;
    int64_t t_out;
    walk_err_t err;
    if (shmtf_lookup(&ctx, tid, sid, time, &x, &t_out, &err) == WALK_OK) return Py_BuildValue("(Os)", Py_True, "");
    if (err.code == WALK_CORRUPT || err.code == WALK_CONTENDED) {
        raise_walk(r, &err, tid, sid);
        return NULL;
    }
    PyObject *cls;
    PyObject *m = walk_message(r, &err, tid, sid, &cls);
    return m ? Py_BuildValue("(ON)", Py_False, m) : NULL;
}

/* tf2 BufferCore::canTransform: (ok, error message) without raising tf2 errors. */
static PyObject *reader_can_transform(ReaderObject *r, PyObject *args) {
    PyObject *target, *source, *time_o;
    if (!PyArg_ParseTuple(args, "UUO", &target, &source, &time_o)) return NULL;
    int64_t time;
    PyObject *msg = NULL;
    if (reader_check_state(r) < 0) return NULL;
    int bad = parse_lookup_time(time_o, &time, "time", &msg); /* tf2's canTransform: false + why */
    if (bad) return bad < 0 ? NULL : Py_BuildValue("(ON)", Py_False, msg);
    if (PyUnicode_Compare(target, source) == 0) return Py_BuildValue("(Os)", Py_True, "");
    uint32_t tid = validate_quiet(r, target, "canTransform argument target_frame", &msg);
    uint32_t sid = 0;
    if (tid) sid = validate_quiet(r, source, "canTransform argument source_frame", &msg);
    if (PyErr_Occurred()) {
        Py_XDECREF(msg);
        return NULL;
    }
    if (!tid || !sid) return msg ? Py_BuildValue("(ON)", Py_False, msg) : NULL;
    return can_walk(r, tid, sid, time);
}

/* tf2 BufferCore::canTransform with a fixed frame. */
static PyObject *reader_can_transform_full(ReaderObject *r, PyObject *args) {
    PyObject *target, *tt_o, *source, *st_o, *fixed;
    if (!PyArg_ParseTuple(args, "UOUOU", &target, &tt_o, &source, &st_o, &fixed)) return NULL;
    int64_t tt, st;
    PyObject *why = NULL;
    if (reader_check_state(r) < 0) return NULL;
    int bad = parse_lookup_time(tt_o, &tt, "target_time", &why);
    if (!bad) bad = parse_lookup_time(st_o, &st, "source_time", &why);
    if (bad) return bad < 0 ? NULL : Py_BuildValue("(ON)", Py_False, why);
    PyObject *names[3] = {target, source, fixed};
    const char *argn[3] = {"canTransform argument target_frame", "canTransform argument source_frame",
                           "canTransform argument fixed_frame"};
    uint32_t ids[3];
    for (int i = 0; i < 3; i++) {
        PyObject *msg = NULL;
        ids[i] = validate_quiet(r, names[i], argn[i], &msg);
        if (PyErr_Occurred()) {
            Py_XDECREF(msg);
            return NULL;
        }
        if (!ids[i]) return msg ? Py_BuildValue("(ON)", Py_False, msg) : NULL;
    }
    PyObject *first = can_walk(r, ids[0], ids[2], tt);
    if (!first || PyTuple_GET_ITEM(first, 0) == Py_False) return first;
    Py_DECREF(first);
    if (reader_check_state(r) < 0) return NULL; /* the tuple's allocation may have run a finalizer */
    return can_walk(r, ids[2], ids[1], st);
}

static int get_vector(PyObject *o, Py_buffer *v, Py_ssize_t itemsize, int writable, const char *what) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(o, v, flags) < 0) return -1;
    if (v->itemsize != itemsize) {
        PyErr_Format(PyExc_TypeError, "%s must hold %zd-byte items", what, itemsize);
        PyBuffer_Release(v);
        return -1;
    }
    return 0;
}

/*
 * Batch lookups over many times. One walk context is kept across the batch, so
 * frames whose sample bracket covers consecutive stamps are read once.
 * mode 0: fill out_t (N,3) and out_q (N,4); mode 1: transform points (N,3) into out (N,3).
 */
static PyObject *batch(ReaderObject *r, PyObject *args, int mode) {
    PyObject *target, *source, *stamps_o, *a_o, *b_o;
    if (!PyArg_ParseTuple(args, "UUOOO", &target, &source, &stamps_o, &a_o, &b_o)) return NULL;
    if (reader_check_state(r) < 0) return NULL;
    Py_buffer sv, av, bv;
    if (get_vector(stamps_o, &sv, 8, 0, "stamps_ns") < 0) return NULL;
    if (get_vector(a_o, &av, 8, mode == 0, mode ? "points" : "translations") < 0) {
        PyBuffer_Release(&sv);
        return NULL;
    }
    if (get_vector(b_o, &bv, 8, 1, mode ? "out" : "rotations") < 0) {
        PyBuffer_Release(&sv);
        PyBuffer_Release(&av);
        return NULL;
    }
    PyObject *result = NULL;
    Py_ssize_t ns = sv.len / 8;
    Py_ssize_t n = mode ? av.len / 24 : ns;
    const int64_t *stamps = sv.buf;
    int identity = PyUnicode_Compare(target, source) == 0;
    uint32_t tid = 0, sid = 0;
    if (mode == 0 && (av.len != ns * 24 || bv.len != ns * 32)) {
        PyErr_SetString(PyExc_ValueError, "output arrays must be (N,3) and (N,4) for N stamps");
        goto out;
    }
    if (mode == 1 && (bv.len != av.len || (ns != 1 && ns != n))) {
        PyErr_SetString(PyExc_ValueError, "stamps_ns must hold one stamp or one per point");
        goto out;
    }
    if (!identity) {
        if (!(tid = validate_frame(r, target, "lookupTransform argument target_frame"))) goto out;
        if (!(sid = validate_frame(r, source, "lookupTransform argument source_frame"))) goto out;
    }
    /* Another thread may release this reader while the GIL is dropped: hold the mapping. */
    Py_buffer hold;
    if (reader_check_state(r) < 0 || PyObject_GetBuffer(r->view.obj, &hold, PyBUF_SIMPLE) < 0) goto out;
    seg_t seg = r->seg;
    walk_ctx_t ctx, lctx;
    if (r->ov) reader_walk_init(r, &ctx, &lctx); /* keeps the GIL: the overlay tables are the reader's */
    else walk_ctx_init(&ctx, &seg);
    walk_err_t err = {.code = WALK_OK};
    ptrdiff_t failed, out_of_range;
    int batched;
    PyThreadState *unlocked = r->ov ? NULL : PyEval_SaveThread();
    failed = q_many(&ctx, &r->plan, &r->plan_busy, identity, tid, sid, stamps, (size_t)ns, (size_t)n, mode,
                    av.buf, bv.buf, &err, &batched, &out_of_range);
    if (unlocked) PyEval_RestoreThread(unlocked);
    PyBuffer_Release(&hold);
    if (out_of_range >= 0) {
        char what[48];
        snprintf(what, sizeof what, "stamps_ns[%td]", out_of_range);
        raise_time_range(what, stamps[out_of_range]);
        goto out;
    }
    if (failed >= 0) {
        raise_walk(r, &err, tid, sid);
        goto out;
    }
    result = PyBool_FromLong(batched); /* whether the batch kernel answered (tests, benches) */
out:
    PyBuffer_Release(&sv);
    PyBuffer_Release(&av);
    PyBuffer_Release(&bv);
    return result;
}

static PyObject *reader_lookup_many(ReaderObject *r, PyObject *args) { return batch(r, args, 0); }
static PyObject *reader_transform_points(ReaderObject *r, PyObject *args) { return batch(r, args, 1); }

/* tf2 allFramesAsString / allFramesAsYAML (text.h) as a new str. */
static PyObject *frames_text(ReaderObject *r, int yaml) {
    if (reader_refresh(r) < 0) return NULL;
    strbuf_t b;
    sb_init(&b);
    int rc = yaml ? text_all_frames_as_yaml(&b, &r->seg, &r->cnames)
                  : text_all_frames_as_string(&b, &r->seg, &r->cnames);
    if (rc != SHMTF_OK) {
        raise_text(rc, &b);
        return NULL;
    }
    PyObject *res = sb_unicode(&b);
    sb_free(&b);
    return res;
}

static PyObject *all_frames_as_string(ReaderObject *r) { return r->ov ? overlay_all_frames(r) : frames_text(r, 0); }

static PyObject *reader_all_frames_as_yaml(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_check_state(r) < 0) return NULL;
    return frames_text(r, 1);
}

static PyObject *reader_all_frames_as_string(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_check_state(r) < 0) return NULL;
    return all_frames_as_string(r);
}

static PyObject *info_tuple(ReaderObject *r, uint32_t id, const frame_info_t *fi) {
    const sample_t *nw = &fi->newest;
    PyObject *auth = PyUnicode_DecodeUTF8(fi->authority, (Py_ssize_t)fi->auth_len, "strict");
    if (!auth) {
        PyErr_Clear();
        PyErr_Format(E_Corrupt, "corrupt segment: frame %u has an authority that is not UTF-8", id);
        return NULL;
    }
    PyObject *parent = fi->count ? PyUnicode_FromString(own_name(r, nw->parent)) : Py_NewRef(Py_None);
    if (!parent) {
        Py_DECREF(auth);
        return NULL;
    }
    PyObject *other = PyUnicode_DecodeUTF8(fi->other_authority, (Py_ssize_t)fi->other_auth_len, "strict");
    if (!other) {
        PyErr_Clear();
        Py_DECREF(auth);
        Py_DECREF(parent);
        PyErr_Format(E_Corrupt, "corrupt segment: frame %u has an other authority that is not UTF-8", id);
        return NULL;
    }
    static const char *kinds[] = {"none", "dynamic", "static"};
    return Py_BuildValue("{sOsNsssIsLsLsNsKsKsNsK}", "name", PyList_GET_ITEM(r->ids, id - 1), "parent", parent,
                         "kind", kinds[fi->kind], "count", fi->count, "newest_ns", (long long)nw->stamp,
                         "oldest_ns", (long long)fi->oldest.stamp, "authority", auth, "inserts",
                         (unsigned long long)fi->inserts, "last_insert_mono_ns", (unsigned long long)fi->last_insert_ns,
                         "other_authority", other, "authority_changes", (unsigned long long)fi->auth_changes);
}

static int reader_live(ReaderObject *r) {
    if (r->has_view) return 0;
    PyErr_SetString(PyExc_ValueError, "reader is released");
    return -1;
}

static PyObject *reader_frames(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_live(r) < 0 || reader_refresh(r) < 0) return NULL;
    uint32_t fc = (uint32_t)PyList_GET_SIZE(r->ids);
    PyObject *list = PyList_New(0);
    for (uint32_t id = 1; list && id <= fc; id++) {
        /* each row is a dict, whose allocation may run the garbage collector and so finalizers
         * (Python code that could release or re-initialise this reader) */
        if (reader_live(r) < 0 || id > (uint32_t)PyList_GET_SIZE(r->ids)) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_RuntimeError, "reader re-initialised during frames()");
            Py_DECREF(list);
            return NULL;
        }
        frame_info_t fi;
        strbuf_t err;
        sb_init(&err);
        int rc = q_frame_info(&r->seg, &r->cnames, id, &fi, &err); /* the core's checks (query.c) */
        if (rc != SHMTF_OK) {
            raise_text(rc, &err);
            Py_DECREF(list);
            return NULL;
        }
        PyObject *t = info_tuple(r, id, &fi);
        if (!t || PyList_Append(list, t) < 0) {
            Py_XDECREF(t);
            Py_DECREF(list);
            return NULL;
        }
        Py_DECREF(t);
    }
    return list;
}

static PyObject *reader_samples(ReaderObject *r, PyObject *name) {
    if (reader_live(r) < 0) return NULL;
    long id = reader_find(r, name);
    if (id <= 0) {
        if (id == 0) PyErr_Format(PyExc_KeyError, "no frame %R", name);
        return NULL;
    }
    sample_t *buf = PyMem_Malloc(sizeof(sample_t) * r->seg.ring_capacity);
    if (!buf) return PyErr_NoMemory();
    int n = frame_read_samples(&r->seg, (uint32_t)id, buf, r->seg.ring_capacity);
    if (n < 0) {
        PyMem_Free(buf);
        walk_err_t e = {.code = -n == GD_CORRUPT ? WALK_CORRUPT : WALK_CONTENDED, .frame = (uint32_t)id};
        raise_walk(r, &e, 0, 0);
        return NULL;
    }
    PyObject *list = PyList_New(n);
    for (int i = 0; list && i < n; i++) {
        sample_t *s = &buf[i];
        PyObject *t = Py_BuildValue("(Ls(ddd)(dddd))", (long long)s->stamp, own_name(r, s->parent), s->t[0],
                                    s->t[1], s->t[2], s->q[0], s->q[1], s->q[2], s->q[3]);
        if (!t) {
            Py_CLEAR(list);
            break;
        }
        PyList_SET_ITEM(list, i, t);
    }
    PyMem_Free(buf);
    return list;
}

static PyObject *header_dict(const uint8_t *b) {
    PyObject *rej = PyDict_New();
    for (int i = 1; rej && i < SHMTF_N_REASONS; i++) {
        if (strncmp(REASON_NAMES[i], "reserved", 8) == 0) continue;
        PyObject *v = PyLong_FromUnsignedLongLong(ld64(b + H_REJECTED + 8 * i));
        if (!v || PyDict_SetItemString(rej, REASON_NAMES[i], v) < 0) Py_CLEAR(rej);
        Py_XDECREF(v);
    }
    if (!rej) return NULL;
    return Py_BuildValue(
        "{sIsKsIsIsIsIsLsKsIsIsKsKsLsIsIsKsKsKsKsIsKsN}", "format_version", ld32(b + H_VERSION), "segment_size",
        (unsigned long long)ld64(b + H_SEGMENT_SIZE), "max_frames", ld32(b + H_MAX_FRAMES), "ring_capacity",
        ld32(b + H_RING_CAPACITY), "name_capacity", ld32(b + H_NAME_CAPACITY), "frame_stride",
        ld32(b + H_FRAME_STRIDE), "cache_time_ns", (long long)ld64(b + H_CACHE_TIME), "incarnation",
        (unsigned long long)ld64(b + H_INCARNATION), "writer_pid", ld32(b + H_WRITER_PID), "state",
        ld32_acq(b + H_STATE), "created_realtime_ns", (unsigned long long)ld64(b + H_CREATED_NS),
        "heartbeat_mono_ns", (unsigned long long)ld64(b + H_HEARTBEAT_NS), "writer_time_ns",
        (long long)ld64(b + H_WRITER_TIME_NS), "clock_kind", ld32(b + H_CLOCK_KIND), "frame_count",
        ld32_acq(b + H_FRAME_COUNT), "stored", (unsigned long long)ld64(b + H_STORED), "overwritten",
        (unsigned long long)ld64(b + H_OVERWRITTEN), "clears", (unsigned long long)ld64(b + H_CLEARS), "messages",
        (unsigned long long)ld64(b + H_MESSAGES), "notify", ld32_acq(b + H_NOTIFY), "authority_changes",
        (unsigned long long)ld64(b + H_AUTHORITY_CHANGES), "rejected", rej);
}

static PyObject *reader_header(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (!r->has_view) {
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return NULL;
    }
    return header_dict(r->seg.base);
}

static PyObject *reader_names(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_live(r) < 0 || reader_refresh(r) < 0) return NULL;
    return PyList_GetSlice(r->ids, 0, PyList_GET_SIZE(r->ids));
}

static PyObject *reader_state(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (!r->has_view) Py_RETURN_NONE;
    return PyLong_FromUnsignedLong(ld32_acq(r->seg.base + H_STATE));
}

static PyObject *reader_clock(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (!r->has_view) {
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return NULL;
    }
    const uint8_t *b = r->seg.base;
    return Py_BuildValue("(KLI)", (unsigned long long)ld64(b + H_HEARTBEAT_NS), (long long)ld64(b + H_WRITER_TIME_NS),
                         ld32(b + H_CLOCK_KIND));
}

/* notify_word() -> the header's notify word (H_NOTIFY), which the writer bumps after a change. */
static PyObject *reader_notify_word(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (!r->has_view) {
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return NULL;
    }
    return PyLong_FromUnsignedLong(ld32_acq(r->seg.base + H_NOTIFY));
}

/* wait_notify(last, timeout_ns) -> word: sleep (GIL released) until the notify word differs
 * from `last` or timeout_ns passes (< 0: no timeout); return the word then. A FUTEX_WAIT through
 * the reader's read-only mapping: the kernel only reads the word. */
static PyObject *reader_wait_notify(ReaderObject *r, PyObject *args) {
    unsigned int last;
    long long timeout_ns;
    if (!PyArg_ParseTuple(args, "IL", &last, &timeout_ns)) return NULL;
    if (!r->has_view) {
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return NULL;
    }
    Py_buffer hold; /* keeps the mapping alive while the GIL is released */
    if (PyObject_GetBuffer(r->view.obj, &hold, PyBUF_SIMPLE) < 0) return NULL;
    const uint8_t *base = r->seg.base;
    Py_BEGIN_ALLOW_THREADS;
    notify_wait(base, (uint32_t)last, timeout_ns);
    Py_END_ALLOW_THREADS;
    unsigned long now = ld32_acq(base + H_NOTIFY);
    PyBuffer_Release(&hold);
    return PyLong_FromUnsignedLong(now);
}

static PyObject *reader_incarnation(ReaderObject *r, void *c) {
    (void)c;
    return PyLong_FromUnsignedLongLong(r->seg.incarnation);
}

/* ================================================================ Overlay
 *
 * A Buffer's local transforms (set_transform on the Buffer) live in a private segment that
 * only this process writes. The reader of that private segment is linked to the reader of
 * the shared segment with set_shared(); its lookups then walk both, in one id space
 * (lookup.h, SHMTF_LOCAL_BASE): a frame name means the local frame while the local store has
 * a cache for it (it was a child there), else the shared frame of that name; an emptied local
 * cache answers with the shared frame of its name when that one has a cache (walk_get), so the
 * shared frame answers whenever the Buffer holds no data of its own, and tf2's empty cache
 * when neither does. The shared segment is only read.
 *
 * The translation tables are rebuilt (under the GIL, as every overlay lookup runs) when
 * either segment's frame count or the local data set changes (touch()), or the shared
 * reader is replaced (a writer restart: the Buffer links the new one).
 *
 * Frame order (allFramesAsString, allFramesAsYAML, loop messages, frame lists) is the order
 * in which the Buffer learned of each frame, as tf2's ids are the order it first heard of
 * each: the shared frames in their id order, and each local frame after the shared frames
 * there were when it was allocated (note_frames; born[]), local frames among themselves in
 * their id order. A name known in both takes the earlier place. Local frames allocated before
 * the current shared segment was linked (no writer yet, or a writer restart) come first.
 */
typedef struct overlay {
    ReaderObject *base;       /* the shared segment's reader (strong reference) */
    seg_t base_seg;
    walk_ctx_t lctx;          /* the persistent context's overlay half: this reader's segment */
    uint32_t *s2c, *l2c;      /* max_frames + 1 entries each */
    uint32_t *s2l, *l2s;      /* the other segment's id of the same name (0: none), as long */
    uint32_t seen_base_fc, seen_own_fc;
    uint64_t gen, seen_gen;   /* local data-set changes (touch), and the one the tables are for */
} overlay_t;

static void overlay_bind(overlay_t *ov, walk_ctx_t *ctx, walk_ctx_t *lctx) {
    ctx->ov = lctx;
    ctx->s2c = ov->s2c;
    ctx->l2c = ov->l2c;
    ctx->l2s = ov->l2s;
    ctx->s2c_n = ov->seen_base_fc + 1;
    ctx->l2c_n = ov->seen_own_fc + 1;
}

/* A walk context for one lookup on `r`: over its segment, or over both when linked. */
static void reader_walk_init(ReaderObject *r, walk_ctx_t *ctx, walk_ctx_t *lctx) {
    if (!r->ov) {
        walk_ctx_init(ctx, &r->seg);
        return;
    }
    walk_ctx_init(ctx, &r->ov->base_seg);
    walk_ctx_init(lctx, &r->seg);
    overlay_bind(r->ov, ctx, lctx);
}

static void overlay_free(ReaderObject *r) {
    overlay_t *ov = r->ov;
    if (!ov) return;
    r->ov = NULL;
    Py_XDECREF(ov->base);
    free(ov->s2c);
    free(ov->l2c);
    free(ov->s2l);
    free(ov->l2s);
    free(ov);
    walk_ctx_init(&r->ctx, &r->seg);
}

static void name_cache_clear(ReaderObject *r) {
    for (int i = 0; i < NAME_CACHE; i++) Py_CLEAR(r->nc_name[i]);
}

/* Whether local frame L has a cache (it was a child here, perhaps emptied since): then its
 * name is local (an empty one gives way to the shared twin in the walk, lookup.h). */
static int local_cached(ReaderObject *r, uint32_t L, int *cached) {
    frame_info_t fi;
    int gd = frame_read_info(&r->seg, L, &fi);
    if (gd != GD_OK) {
        walk_err_t e = {.code = gd == GD_CORRUPT ? WALK_CORRUPT : WALK_CONTENDED, .frame = SHMTF_LOCAL_BASE + L};
        raise_walk(r, &e, 0, 0);
        return -1;
    }
    *cached = fi.kind != KIND_NONE;
    return 0;
}

static int overlay_base_ok(ReaderObject *r);

/* Shared frames there are now (0 while not linked): a local frame allocated now comes after them. */
static uint32_t overlay_shared_count(ReaderObject *r) {
    if (!r->ov || !overlay_base_ok(r)) return 0;
    uint32_t fc = ld32_acq(r->ov->base_seg.base + H_FRAME_COUNT);
    return fc > r->ov->base_seg.max_frames ? r->ov->base_seg.max_frames : fc;
}

/* Record `shared_count` as the birth of every local frame allocated since the last call. */
static int born_note(ReaderObject *r, uint32_t shared_count) {
    uint32_t fc = ld32_acq(r->seg.base + H_FRAME_COUNT);
    if (fc > r->seg.max_frames) fc = r->seg.max_frames;
    if (fc <= r->born_n) return 0;
    if (!r->born && !(r->born = calloc((size_t)r->seg.max_frames + 1, sizeof(uint32_t)))) {
        PyErr_NoMemory();
        return -1;
    }
    for (uint32_t L = r->born_n + 1; L <= fc; L++) r->born[L] = shared_count;
    r->born_n = fc;
    return 0;
}

/* note_frames(): the local store may have allocated frames; they come after today's shared ones. */
static PyObject *reader_note_frames(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_live(r) < 0 || born_note(r, overlay_shared_count(r)) < 0) return NULL;
    Py_RETURN_NONE;
}

static long dict_id(PyObject *names, PyObject *name) {
    PyObject *v = PyDict_GetItemWithError(names, name);
    if (!v) return PyErr_Occurred() ? -1 : 0;
    return PyLong_AsLong(v);
}

static int overlay_rebuild(ReaderObject *r) {
    overlay_t *ov = r->ov;
    ReaderObject *base = ov->base;
    if (reader_refresh(base) < 0 || reader_refresh(r) < 0) return -1;
    uint32_t nb = (uint32_t)PyList_GET_SIZE(base->ids), nl = (uint32_t)PyList_GET_SIZE(r->ids);
    if (born_note(r, nb) < 0) return -1; /* frames allocated without note_frames: from now on */
    ov->seen_gen = ov->gen;
    for (uint32_t L = 1; L <= nl; L++) {
        int cached;
        if (local_cached(r, L, &cached) < 0) return -1;
        long S = dict_id(base->names, PyList_GET_ITEM(r->ids, L - 1));
        if (S < 0) return -1;
        ov->l2s[L] = (uint32_t)S;
        ov->l2c[L] = S > 0 && !cached ? (uint32_t)S : SHMTF_LOCAL_BASE + L;
    }
    for (uint32_t S = 1; S <= nb; S++) {
        long L = dict_id(r->names, PyList_GET_ITEM(base->ids, S - 1));
        if (L < 0) return -1;
        ov->s2l[S] = (uint32_t)L;
        ov->s2c[S] = L > 0 && ov->l2c[L] == SHMTF_LOCAL_BASE + (uint32_t)L ? ov->l2c[L] : S;
    }
    ov->seen_base_fc = nb;
    ov->seen_own_fc = nl;
    overlay_bind(ov, &r->ctx, &ov->lctx);
    walk_ctx_refresh(&r->ctx);
    name_cache_clear(r); /* a name may mean another frame now */
    return 0;
}

/* 1: the linked shared reader is usable; 0: it was released or superseded (re-link). */
static int overlay_base_ok(ReaderObject *r) {
    ReaderObject *base = r->ov->base;
    return base->has_view && ld32(base->seg.base + H_STATE) != STATE_SUPERSEDED;
}

/* Make the tables current; -1 with an exception (SegmentSupersededError: link the new reader). */
static int overlay_sync(ReaderObject *r) {
    overlay_t *ov = r->ov;
    if (!overlay_base_ok(r)) {
        PyErr_SetString(E_Superseded, "the shared segment these local transforms were linked to was replaced "
                                      "by a newer writer");
        return -1;
    }
    uint32_t fb = ld32_acq(ov->base_seg.base + H_FRAME_COUNT), fl = ld32_acq(r->seg.base + H_FRAME_COUNT);
    if (fb != ov->seen_base_fc || fl != ov->seen_own_fc || ov->gen != ov->seen_gen) return overlay_rebuild(r);
    return 0;
}

/* For BufferBase's fast path: 1 ready, 0 leave the call to Python (re-link), -1 error. */
static int overlay_ready(ReaderObject *r) {
    if (!overlay_base_ok(r)) return 0;
    return overlay_sync(r) < 0 ? -1 : 1;
}

static long overlay_find(ReaderObject *r, PyObject *name) {
    if (overlay_sync(r) < 0) return -1;
    overlay_t *ov = r->ov;
    long L = dict_id(r->names, name);
    if (L < 0) return -1;
    if (L > 0) return (uint32_t)L <= ov->seen_own_fc ? ov->l2c[L] : SHMTF_LOCAL_BASE + (uint32_t)L;
    long S = dict_id(ov->base->names, name);
    if (S <= 0) return S;
    return (uint32_t)S <= ov->seen_base_fc ? ov->s2c[S] : (uint32_t)S;
}

static const char *overlay_name(ReaderObject *r, uint32_t id) {
    if (id <= SHMTF_LOCAL_BASE) return reader_name(r->ov->base, id);
    uint32_t L = id - SHMTF_LOCAL_BASE;
    if (L > (uint32_t)PyList_GET_SIZE(r->ids) && reader_refresh(r) < 0) {
        PyErr_Clear();
        return "?";
    }
    if (L > (uint32_t)PyList_GET_SIZE(r->ids)) return "?";
    const char *s = PyUnicode_AsUTF8(PyList_GET_ITEM(r->ids, L - 1));
    return s ? s : "?";
}

static const char *own_name(ReaderObject *r, uint32_t id) {
    return r->ov && id ? overlay_name(r, SHMTF_LOCAL_BASE + id) : reader_name(r, id);
}

static int frames_line(PyObject *parts, ReaderObject *r, walk_ctx_t *ctx, uint32_t id) {
    int64_t stamp;
    uint32_t parent;
    int gd = walk_latest(ctx, id, &stamp, &parent);
    if (gd == GD_NO_CACHE) return 0;
    if (gd != GD_OK) parent = 0;
    PyObject *line = PyUnicode_FromFormat("Frame %s exists with parent %s.\n", reader_name(r, id), reader_name(r, parent));
    int rc = line ? PyList_Append(parts, line) : -1;
    Py_XDECREF(line);
    return rc;
}

typedef struct {
    uint64_t key;
    uint32_t id;
} order_t;

/* The place of a frame in the Buffer's order (see above): shared frame S at 2S, local frame L
 * just after the born[L] shared frames there were then, local frames in id order among them. */
static uint64_t order_shared(uint32_t S) { return (uint64_t)2 * S << 32; }
static uint64_t order_local(ReaderObject *r, uint32_t L) {
    uint32_t b = r->born && L <= r->born_n ? r->born[L] : r->ov->seen_base_fc;
    return ((uint64_t)2 * b + 1) << 32 | L;
}

static int order_cmp(const void *a, const void *b) {
    uint64_t x = ((const order_t *)a)->key, y = ((const order_t *)b)->key;
    return (x > y) - (x < y);
}

/* Every frame of the walk, once, by canonical id, in the Buffer's order (malloc'd; *n of them). */
static order_t *overlay_order(ReaderObject *r, uint32_t *n) {
    overlay_t *ov = r->ov;
    order_t *o = malloc(((size_t)ov->seen_base_fc + ov->seen_own_fc + 1) * sizeof *o);
    if (!o) {
        PyErr_NoMemory();
        return NULL;
    }
    uint32_t k = 0;
    for (uint32_t S = 1; S <= ov->seen_base_fc; S++) {
        if (ov->s2c[S] != S) continue;
        uint64_t key = order_shared(S);
        uint32_t L = ov->s2l[S];
        if (L && order_local(r, L) < key) key = order_local(r, L);
        o[k++] = (order_t){key, S};
    }
    for (uint32_t L = 1; L <= ov->seen_own_fc; L++) {
        if (ov->l2c[L] != SHMTF_LOCAL_BASE + L) continue;
        uint64_t key = order_local(r, L);
        uint32_t S = ov->l2s[L];
        if (S && order_shared(S) < key) key = order_shared(S);
        o[k++] = (order_t){key, SHMTF_LOCAL_BASE + L};
    }
    qsort(o, k, sizeof *o, order_cmp);
    *n = k;
    return o;
}

/* tf2 allFramesAsString over both segments, in the Buffer's order. */
static PyObject *overlay_all_frames(ReaderObject *r) {
    if (overlay_sync(r) < 0) return NULL;
    uint32_t n;
    order_t *o = overlay_order(r, &n);
    if (!o) return NULL;
    PyObject *parts = PyList_New(0);
    if (!parts) goto fail;
    walk_ctx_t ctx, lctx;
    reader_walk_init(r, &ctx, &lctx);
    for (uint32_t i = 0; i < n; i++)
        if (frames_line(parts, r, &ctx, o[i].id) < 0) goto fail;
    free(o);
    PyObject *empty = PyUnicode_FromString("");
    PyObject *res = empty ? PyUnicode_Join(empty, parts) : NULL;
    Py_XDECREF(empty);
    Py_DECREF(parts);
    return res;
fail:
    free(o);
    Py_XDECREF(parts);
    return NULL;
}

/* ordered_frame_names(): every frame name the lookups know, in the Buffer's order (tf2's id
 * order; for a plain reader its id order). */
static PyObject *reader_ordered_frame_names(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_live(r) < 0 || reader_refresh(r) < 0) return NULL;
    if (!r->ov) return PyList_GetSlice(r->ids, 0, PyList_GET_SIZE(r->ids));
    if (overlay_sync(r) < 0) return NULL;
    uint32_t n;
    order_t *o = overlay_order(r, &n);
    if (!o) return NULL;
    PyObject *out = PyList_New(n);
    for (uint32_t i = 0; out && i < n; i++) {
        uint32_t id = o[i].id;
        PyObject *ids = id > SHMTF_LOCAL_BASE ? r->ids : r->ov->base->ids;
        PyList_SET_ITEM(out, i, Py_NewRef(PyList_GET_ITEM(ids, (id > SHMTF_LOCAL_BASE ? id - SHMTF_LOCAL_BASE : id) - 1)));
    }
    free(o);
    return out;
}

/* set_shared(reader or None): answer this reader's lookups together with that segment. */
static PyObject *reader_set_shared(ReaderObject *r, PyObject *arg) {
    if (reader_live(r) < 0) return NULL;
    if (arg == Py_None) {
        overlay_free(r);
        name_cache_clear(r);
        Py_RETURN_NONE;
    }
    if (!Py_IS_TYPE(arg, &ReaderType)) {
        PyErr_Format(PyExc_TypeError, "set_shared takes a Reader or None, not %.100s", Py_TYPE(arg)->tp_name);
        return NULL;
    }
    ReaderObject *base = (ReaderObject *)arg;
    if (base == r || base->ov) {
        PyErr_SetString(PyExc_ValueError, "set_shared: the shared reader must be another reader without local "
                                          "transforms of its own");
        return NULL;
    }
    if (reader_live(base) < 0) return NULL;
    if (r->ov && r->ov->base == base) Py_RETURN_NONE;
    overlay_t *ov = calloc(1, sizeof *ov);
    if (ov) {
        ov->s2c = calloc((size_t)base->seg.max_frames + 1, sizeof(uint32_t));
        ov->l2c = calloc((size_t)r->seg.max_frames + 1, sizeof(uint32_t));
        ov->s2l = calloc((size_t)base->seg.max_frames + 1, sizeof(uint32_t));
        ov->l2s = calloc((size_t)r->seg.max_frames + 1, sizeof(uint32_t));
    }
    if (!ov || !ov->s2c || !ov->l2c || !ov->s2l || !ov->l2s || born_note(r, 0) < 0) {
        if (ov) {
            free(ov->s2c);
            free(ov->l2c);
            free(ov->s2l);
            free(ov->l2s);
            free(ov);
        }
        return PyErr_Occurred() ? NULL : PyErr_NoMemory();
    }
    /* a new shared segment: the local frames known so far were learned before all of its frames */
    for (uint32_t L = 1; L <= r->born_n; L++) r->born[L] = 0;
    overlay_free(r);
    Py_INCREF(base);
    ov->base = base;
    ov->base_seg = base->seg;
    ov->gen = 1; /* != seen_gen: the first sync builds the tables */
    r->ov = ov;
    walk_ctx_init(&r->ctx, &ov->base_seg);
    walk_ctx_init(&ov->lctx, &r->seg);
    overlay_bind(ov, &r->ctx, &ov->lctx);
    if (overlay_sync(r) < 0) {
        overlay_free(r);
        return NULL;
    }
    Py_RETURN_NONE;
}

/* touch(): the local data set changed (a frame got its first sample, or clear()). */
static PyObject *reader_touch(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (r->ov) r->ov->gen++;
    name_cache_clear(r);
    Py_RETURN_NONE;
}

static PyObject *reader_shared(ReaderObject *r, void *c) {
    (void)c;
    return Py_NewRef(r->ov ? (PyObject *)r->ov->base : Py_None);
}

/* ---- tf2_py BufferCore entry points that need the walk itself ---- */

static PyObject *E_Transform; /* tf2.TransformException, fetched on first use */

/* get_latest_common_time(target, source) -> int ns, as tf2_py (which wraps it in rclpy Time) */
static PyObject *reader_latest_common_time(ReaderObject *r, PyObject *args) {
    PyObject *target, *source;
    if (!PyArg_ParseTuple(args, "OO", &target, &source)) return NULL;
    if (reader_check_state(r) < 0) return NULL;
    uint32_t tid = validate_frame(r, target, "get_latest_common_time");
    if (!tid) return NULL;
    uint32_t sid = validate_frame(r, source, "get_latest_common_time");
    if (!sid) return NULL;
    walk_ctx_t ctx, lctx;
    reader_walk_init(r, &ctx, &lctx);
    walk_err_t err;
    int64_t time = 0;
    if (shmtf_latest_common_time(&ctx, tid, sid, &time, &err) == WALK_OK) return PyLong_FromLongLong(time);
    if (err.code == WALK_CORRUPT || err.code == WALK_CONTENDED) {
        raise_walk(r, &err, tid, sid);
        return NULL;
    }
    if (!E_Transform) {
        PyObject *errors = PyImport_ImportModule("shmtf.errors");
        if (!errors) return NULL;
        E_Transform = PyObject_GetAttrString(errors, "TransformException");
        Py_DECREF(errors);
        if (!E_Transform) return NULL;
    }
    PyObject *cls;
    PyObject *m = walk_message(r, &err, tid, sid, &cls);
    if (m) {
        PyErr_SetObject(E_Transform, m); /* tf2_py raises the base class here, with tf2's text */
        Py_DECREF(m);
    }
    return NULL;
}

/* tf2 durationToSec / timeToSec: whole seconds (int32, as tf2) + 1e-9 * the nanoseconds left. */
static double tf2_to_sec(int64_t ns) {
    int32_t nsec = (int32_t)(ns % 1000000000LL);
    int32_t sec = (int32_t)((ns - nsec) / 1000000000LL);
    return (double)sec + 1e-9 * (double)nsec;
}

/* tf2 timeFromSec (durationFromSec). */
static int64_t tf2_from_sec(double t) {
    int32_t sec = (int32_t)floor(t);
    int32_t nsec = (int32_t)round((t - sec) * 1e9);
    sec += nsec / 1000000000;
    nsec %= 1000000000;
    return (int64_t)sec * 1000000000LL + nsec;
}

/* tf2 lookupTransformImpl(target, source, time) by name: identity for equal names, else the walk. */
static int velocity_leg(ReaderObject *r, walk_ctx_t *ctx, PyObject *target, PyObject *source, int64_t time,
                        xform_t *out) {
    int64_t t_out;
    if (same_name(target, source)) {
        xform_identity(out);
        return 0;
    }
    return lookup_one(r, ctx, target, source, time, out, &t_out);
}

static void mat_vec(const double m[9], const double v[3], double out[3]) {
    for (int i = 0; i < 3; i++) out[i] = m[i * 3 + 0] * v[0] + m[i * 3 + 1] * v[1] + m[i * 3 + 2] * v[2];
}

/* tf2 Matrix3x3::inverse */
static void mat_inverse(const double m[9], double out[9]) {
#define M(r, c) m[(r) * 3 + (c)]
#define COFAC(r1, c1, r2, c2) (M(r1, c1) * M(r2, c2) - M(r1, c2) * M(r2, c1))
    double co[3] = {COFAC(1, 1, 2, 2), COFAC(1, 2, 2, 0), COFAC(1, 0, 2, 1)};
    double det = M(0, 0) * co[0] + M(0, 1) * co[1] + M(0, 2) * co[2];
    double s = 1.0 / det;
    double v[9] = {co[0] * s, COFAC(0, 2, 2, 1) * s, COFAC(0, 1, 1, 2) * s,
                   co[1] * s, COFAC(0, 0, 2, 2) * s, COFAC(0, 2, 1, 0) * s,
                   co[2] * s, COFAC(0, 1, 2, 0) * s, COFAC(0, 0, 1, 1) * s};
    memcpy(out, v, sizeof v);
#undef COFAC
#undef M
}

/*
 * tf2 BufferCore::lookupVelocity(tracking, observation, reference, reference_point,
 * reference_point_frame, time, averaging_interval), operation for operation.
 * velocity(tracking, observation, reference, (px, py, pz), reference_point_frame, time_ns,
 * interval_ns) -> ((vx, vy, vz), (wx, wy, wz), stamp_ns)
 */
static PyObject *reader_velocity(ReaderObject *r, PyObject *args) {
    PyObject *tracking, *observation, *reference, *ref_point_frame, *time_o, *interval_o;
    double p[3];
    if (!PyArg_ParseTuple(args, "UUU(ddd)UOO", &tracking, &observation, &reference, &p[0], &p[1], &p[2],
                          &ref_point_frame, &time_o, &interval_o))
        return NULL;
    int64_t time_ns, interval_ns;
    if (reader_check_state(r) < 0 || parse_stamp(time_o, &time_ns, "time") < 0 ||
        parse_stamp(interval_o, &interval_ns, "averaging_interval") < 0)
        return NULL;
    walk_ctx_t ctx, lctx;
    reader_walk_init(r, &ctx, &lctx);
    /* the latest common time of observation and tracking; 0 when either is unknown or it fails */
    int64_t latest = 0;
    long oid = reader_find(r, observation), tid = oid < 0 ? -1 : reader_find(r, tracking);
    if (oid < 0 || tid < 0) return NULL;
    if (oid > 0 && tid > 0) {
        walk_err_t err;
        int64_t t = 0;
        if (shmtf_latest_common_time(&ctx, (uint32_t)oid, (uint32_t)tid, &t, &err) == WALK_OK) latest = t;
    }
    double time_s = tf2_to_sec(time_ns);
    double interval_s = (double)interval_ns / 1e9;
    double a = time_s + interval_s * 0.5, b = tf2_to_sec(latest);
    double end_time = b < a ? b : a;
    double lo = 0.00001 + interval_s;
    double start_time = (lo < end_time ? end_time : lo) - interval_s;
    double corrected = end_time - start_time;
    xform_t start, end, inv, orig, desired;
    if (velocity_leg(r, &ctx, observation, tracking, tf2_from_sec(start_time), &start) < 0 ||
        velocity_leg(r, &ctx, observation, tracking, tf2_from_sec(end_time), &end) < 0)
        return NULL;
    double sinv[9], temp[9], q[4];
    mat_inverse(start.m, sinv);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            temp[i * 3 + j] = sinv[i * 3 + 0] * end.m[0 * 3 + j] + sinv[i * 3 + 1] * end.m[1 * 3 + j] +
                              sinv[i * 3 + 2] * end.m[2 * 3 + j];
    quat_from_matrix(temp, q);
    double axis[3] = {1.0, 0.0, 0.0};
    double s_squared = 1.0 - pow(q[3], 2.0);
    if (!(s_squared < 10.0 * DBL_EPSILON)) {
        double s = sqrt(s_squared);
        axis[0] = q[0] / s;
        axis[1] = q[1] / s;
        axis[2] = q[2] / s;
    }
    double w = q[3] < -1.0 ? -1.0 : q[3] > 1.0 ? 1.0 : q[3];
    double ang = 2.0 * acos(w);
    double o[3];
    mat_vec(start.m, axis, o);
    double twist_vel[3], twist_rot[3];
    for (int i = 0; i < 3; i++) twist_vel[i] = (end.t[i] - start.t[i]) / corrected;
    double k = ang / corrected;
    for (int i = 0; i < 3; i++) twist_rot[i] = o[i] * k;
    int64_t at = tf2_from_sec(time_s);
    if (velocity_leg(r, &ctx, reference, tracking, at, &inv) < 0) return NULL;
    double out_rot[3], out_vel[3], bv[3];
    mat_vec(inv.m, twist_rot, out_rot);
    mat_vec(inv.m, twist_vel, bv);
    double cr[3] = {inv.t[1] * out_rot[2] - inv.t[2] * out_rot[1], inv.t[2] * out_rot[0] - inv.t[0] * out_rot[2],
                    inv.t[0] * out_rot[1] - inv.t[1] * out_rot[0]};
    for (int i = 0; i < 3; i++) out_vel[i] = bv[i] + cr[i];
    static const double zero[3] = {0.0, 0.0, 0.0};
    double rp_orig[3], rp_desired[3];
    if (velocity_leg(r, &ctx, reference, tracking, at, &orig) < 0 ||
        velocity_leg(r, &ctx, reference, ref_point_frame, at, &desired) < 0)
        return NULL;
    xform_apply(&orig, zero, rp_orig);
    xform_apply(&desired, p, rp_desired);
    for (int i = 0; i < 3; i++) out_vel[i] = out_vel[i] + out_rot[i] * (rp_desired[i] - rp_orig[i]);
    int64_t stamp = tf2_from_sec(start_time + interval_s * 0.5);
    return Py_BuildValue("((ddd)(ddd)L)", out_vel[0], out_vel[1], out_vel[2], out_rot[0], out_rot[1], out_rot[2],
                         (long long)stamp);
}

static PyMethodDef reader_methods[] = {
    {"lookup", (PyCFunction)(void (*)(void))reader_lookup, METH_FASTCALL,
     "lookup(target, source, time_ns) -> Transform"},
    {"lookup_full", (PyCFunction)reader_lookup_full, METH_VARARGS,
     "lookup_full(target, target_time, source, source_time, fixed) -> Transform"},
    {"can_transform", (PyCFunction)reader_can_transform, METH_VARARGS,
     "can_transform(target, source, time_ns) -> (bool, str)"},
    {"can_transform_full", (PyCFunction)reader_can_transform_full, METH_VARARGS,
     "can_transform_full(target, target_time, source, source_time, fixed) -> (bool, str)"},
    {"lookup_many", (PyCFunction)reader_lookup_many, METH_VARARGS,
     "lookup_many(target, source, stamps_int64, out_t_Nx3, out_q_Nx4) -> batched: bool"},
    {"transform_points", (PyCFunction)reader_transform_points, METH_VARARGS,
     "transform_points(target, source, stamps_int64 (1 or N), points_Nx3, out_Nx3) -> batched: bool"},
    {"all_frames_as_string", (PyCFunction)reader_all_frames_as_string, METH_NOARGS,
     "tf2's allFramesAsString (built by the core, text.c)"},
    {"all_frames_as_yaml", (PyCFunction)reader_all_frames_as_yaml, METH_NOARGS,
     "tf2's allFramesAsYAML, byte for byte (built by the core, text.c)"},
    {"frames", (PyCFunction)reader_frames, METH_NOARGS, "per-frame bookkeeping, in frame id order"},
    {"samples", (PyCFunction)reader_samples, METH_O, "samples(name) -> [(stamp, parent, t, q)], oldest first"},
    {"header", (PyCFunction)reader_header, METH_NOARGS, "the header fields as a dict"},
    {"frame_names", (PyCFunction)reader_names, METH_NOARGS, "frame names in id order"},
    {"state", (PyCFunction)reader_state, METH_NOARGS, "writer state word"},
    {"clock", (PyCFunction)reader_clock, METH_NOARGS, "(heartbeat_mono_ns, writer_time_ns, clock_kind)"},
    {"release", (PyCFunction)reader_release, METH_NOARGS, "drop the buffer; the reader is unusable after"},
    {"set_shared", (PyCFunction)reader_set_shared, METH_O,
     "set_shared(reader or None): answer lookups on this (local) reader together with that shared segment"},
    {"touch", (PyCFunction)reader_touch, METH_NOARGS,
     "touch(): the local data set changed (a frame got its first sample, or a clear)"},
    {"note_frames", (PyCFunction)reader_note_frames, METH_NOARGS,
     "note_frames(): frames this (local) store allocated since the last call come after the shared "
     "frames there are now (the Buffer's frame order)"},
    {"ordered_frame_names", (PyCFunction)reader_ordered_frame_names, METH_NOARGS,
     "every frame name lookups know, in the Buffer's order (tf2's id order)"},
    {"latest_common_time", (PyCFunction)reader_latest_common_time, METH_VARARGS,
     "latest_common_time(target, source) -> int ns (tf2 getLatestCommonTime)"},
    {"velocity", (PyCFunction)reader_velocity, METH_VARARGS,
     "velocity(tracking, observation, reference, (px, py, pz), reference_point_frame, time_ns, interval_ns)"
     " -> ((vx, vy, vz), (wx, wy, wz), stamp_ns)"},
    {"notify_word", (PyCFunction)reader_notify_word, METH_NOARGS, "the header's notify word"},
    {"wait_notify", (PyCFunction)reader_wait_notify, METH_VARARGS,
     "wait_notify(last, timeout_ns) -> word: sleep until the notify word differs from last"},
    {NULL}};

static PyGetSetDef reader_getset[] = {{"incarnation", (getter)reader_incarnation, NULL, NULL, NULL},
                                      {"shared", (getter)reader_shared, NULL, "the linked shared reader, or None", NULL},
                                      {NULL}};

static PyTypeObject ReaderType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf._core.Reader",
    .tp_basicsize = sizeof(ReaderObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Reader(buffer): lookups over a mapped segment (read-only is enough).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)reader_init,
    .tp_dealloc = (destructor)reader_dealloc,
    .tp_methods = reader_methods,
    .tp_getset = reader_getset,
};

/* ================================================================ BufferBase */

/*
 * The C base of shmtf.Buffer. Its lookup() answers the common call
 * (str, str, int time, no timeout) without entering Python code; everything
 * else (rclpy times, timeouts, a writer restart) goes to the Python method
 * _lookup_slow, which has the same signature.
 */
typedef struct {
    PyObject_HEAD
    PyObject *reader; /* a Reader, or None */
} BufferBaseObject;

static void bufferbase_dealloc(BufferBaseObject *b) {
    Py_CLEAR(b->reader);
    Py_TYPE(b)->tp_free((PyObject *)b);
}

static PyObject *S_nanoseconds;

/* int nanoseconds from an int or an object with an int `nanoseconds` (rclpy Time/Duration); 0 if not. */
static int fast_ns(PyObject *o, int64_t *out) {
    if (PyLong_CheckExact(o)) {
        int overflow;
        long long v = PyLong_AsLongLongAndOverflow(o, &overflow);
        if (overflow || (v == -1 && PyErr_Occurred())) {
            PyErr_Clear();
            return 0; /* the slow path reports it */
        }
        *out = v;
        return 1;
    }
    if (PyLong_Check(o) || PyFloat_Check(o) || PyUnicode_Check(o)) return 0;
    PyObject *ns = PyObject_GetAttr(o, S_nanoseconds);
    if (!ns) {
        PyErr_Clear();
        return 0;
    }
    int ok = fast_ns(ns, out) && PyLong_CheckExact(ns);
    Py_DECREF(ns);
    return ok;
}

static int is_zero_timeout(PyObject *o) {
    if (o == Py_None) return 1;
    if (PyFloat_CheckExact(o)) return PyFloat_AS_DOUBLE(o) == 0.0;
    int64_t ns;
    return fast_ns(o, &ns) && ns == 0;
}

/* ---- geometry_msgs/TransformStamped built in C (classes registered from Python) ---- */

enum { M_TS, M_HEADER, M_TIME, M_TF, M_VEC, M_QUAT, M_N };
static PyObject *MSG[M_N];
static int MSG_CHECK[M_N]; /* class has a _check_fields slot (Jazzy) */
static PyObject *S_check_fields, *S_header, *S_child_frame_id, *S_transform, *S_stamp, *S_frame_id, *S_sec,
    *S_nanosec, *S_translation, *S_rotation, *S_x, *S_y, *S_z, *S_w;

static PyObject *mod_set_message_classes(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *c[M_N];
    if (!PyArg_ParseTuple(args, "O!O!O!O!O!O!", &PyType_Type, &c[0], &PyType_Type, &c[1], &PyType_Type, &c[2],
                          &PyType_Type, &c[3], &PyType_Type, &c[4], &PyType_Type, &c[5]))
        return NULL;
    for (int i = 0; i < M_N; i++) {
        PyObject *slots = PyObject_GetAttrString(c[i], "__slots__");
        if (!slots) return NULL;
        int has = PySequence_Contains(slots, S_check_fields);
        Py_DECREF(slots);
        if (has < 0) return NULL;
        MSG_CHECK[i] = has;
        Py_XSETREF(MSG[i], Py_NewRef(c[i]));
    }
    Py_RETURN_NONE;
}

/* An instance without running __init__ (its validation would only cost time), fields set after. */
static PyObject *msg_new(int k) {
    PyTypeObject *t = (PyTypeObject *)MSG[k];
    PyObject *o = t->tp_alloc(t, 0);
    if (o && MSG_CHECK[k] && PyObject_SetAttr(o, S_check_fields, Py_False) < 0) Py_CLEAR(o);
    return o;
}

static int set_steal(PyObject *o, PyObject *name, PyObject *v) {
    if (!v) return -1;
    int rc = PyObject_SetAttr(o, name, v);
    Py_DECREF(v);
    return rc;
}

static PyObject *message_from(TransformObject *t) {
    if (!stamp_in_range(t->stamp)) { /* a Transform made by hand: builtin_interfaces/Time's sec is int32 */
        PyErr_Format(PyExc_ValueError, "stamp_ns %lld is out of range: %s", (long long)t->stamp, STAMP_RANGE_TEXT);
        return NULL;
    }
    PyObject *ts = msg_new(M_TS), *hd = msg_new(M_HEADER), *tm = msg_new(M_TIME), *tf = msg_new(M_TF),
             *vec = msg_new(M_VEC), *q = msg_new(M_QUAT);
    PyObject *res = NULL;
    if (!ts || !hd || !tm || !tf || !vec || !q) goto out;
    int64_t sec = t->stamp / 1000000000LL, nsec = t->stamp % 1000000000LL;
    if (nsec < 0) { /* floor division, as divmod */
        nsec += 1000000000LL;
        sec -= 1;
    }
    if (set_steal(tm, S_sec, PyLong_FromLongLong(sec)) < 0 || set_steal(tm, S_nanosec, PyLong_FromLongLong(nsec)) < 0 ||
        PyObject_SetAttr(hd, S_stamp, tm) < 0 || PyObject_SetAttr(hd, S_frame_id, t->frame_id) < 0 ||
        set_steal(vec, S_x, PyFloat_FromDouble(t->t[0])) < 0 || set_steal(vec, S_y, PyFloat_FromDouble(t->t[1])) < 0 ||
        set_steal(vec, S_z, PyFloat_FromDouble(t->t[2])) < 0 || set_steal(q, S_x, PyFloat_FromDouble(t->q[0])) < 0 ||
        set_steal(q, S_y, PyFloat_FromDouble(t->q[1])) < 0 || set_steal(q, S_z, PyFloat_FromDouble(t->q[2])) < 0 ||
        set_steal(q, S_w, PyFloat_FromDouble(t->q[3])) < 0 || PyObject_SetAttr(tf, S_translation, vec) < 0 ||
        PyObject_SetAttr(tf, S_rotation, q) < 0 || PyObject_SetAttr(ts, S_header, hd) < 0 ||
        PyObject_SetAttr(ts, S_child_frame_id, t->child_frame_id) < 0 || PyObject_SetAttr(ts, S_transform, tf) < 0)
        goto out;
    res = Py_NewRef(ts);
out:
    Py_XDECREF(ts);
    Py_XDECREF(hd);
    Py_XDECREF(tm);
    Py_XDECREF(tf);
    Py_XDECREF(vec);
    Py_XDECREF(q);
    return res;
}

static PyObject *transform_to_message(PyObject *self, PyObject *t) {
    (void)self;
    if (!Py_IS_TYPE(t, &TransformType)) {
        PyErr_SetString(PyExc_TypeError, "expected a shmtf.Transform");
        return NULL;
    }
    if (!MSG[0]) {
        PyErr_SetString(PyExc_RuntimeError, "message classes not registered");
        return NULL;
    }
    return message_from((TransformObject *)t);
}

/* Forward a call the fast path does not take to the Python method `method` of the same signature. */
static PyObject *call_slow(BufferBaseObject *b, const char *method, PyObject *const *args, Py_ssize_t nargs,
                           PyObject *kwnames, const char *usage) {
    Py_ssize_t nk = kwnames ? PyTuple_GET_SIZE(kwnames) : 0;
    if (nargs + nk > 4) {
        PyErr_Format(PyExc_TypeError, "%s: too many arguments", usage);
        return NULL;
    }
    PyObject *name = PyUnicode_FromString(method);
    if (!name) return NULL;
    PyObject *stack[5];
    stack[0] = (PyObject *)b;
    for (Py_ssize_t i = 0; i < nargs + nk; i++) stack[1 + i] = args[i];
    PyObject *res = PyObject_VectorcallMethod(name, stack, (size_t)(nargs + 1), kwnames);
    Py_DECREF(name);
    return res;
}

/* Sentinel: the fast path does not take this call (Python's slow path does). */
#define NOT_HANDLED ((PyObject *)&_Py_NotImplementedStruct)

/* lookup(target, source[, time[, timeout]]) with int/rclpy time and a zero timeout, on a live reader. */
static PyObject *bufferbase_fast(BufferBaseObject *b, PyObject *const *args, Py_ssize_t nargs, PyObject *kwnames) {
    PyObject *rd = b->reader;
    int64_t time = 0;
    if (kwnames != NULL || nargs < 2 || nargs > 4 || !rd || !Py_IS_TYPE(rd, &ReaderType)) return NOT_HANDLED;
    if (nargs >= 3 && !fast_ns(args[2], &time)) return NOT_HANDLED;
    if (nargs == 4 && !is_zero_timeout(args[3])) return NOT_HANDLED;
    ReaderObject *r = (ReaderObject *)rd;
    if (!r->has_view || ld32(r->seg.base + H_STATE) == STATE_SUPERSEDED) return NOT_HANDLED;
    if (r->ov) {
        int ready = overlay_ready(r);
        if (ready <= 0) return ready < 0 ? NULL : NOT_HANDLED;
    }
    return lookup_at(r, args[0], args[1], time);
}

static PyObject *bufferbase_lookup_transform(BufferBaseObject *b, PyObject *const *args, size_t nargsf,
                                             PyObject *kwnames) {
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    if (MSG[0] && nargs >= 3) {
        PyObject *res = bufferbase_fast(b, args, nargs, kwnames);
        if (res != NOT_HANDLED) {
            if (!res) return NULL;
            PyObject *msg = message_from((TransformObject *)res);
            Py_DECREF(res);
            return msg;
        }
    }
    return call_slow(b, "_lookup_transform_slow", args, nargs, kwnames,
                     "lookup_transform(target_frame, source_frame, time, timeout=None)");
}
static PyObject *bufferbase_lookup(BufferBaseObject *b, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    PyObject *res = bufferbase_fast(b, args, nargs, kwnames);
    if (res != NOT_HANDLED) return res;
    return call_slow(b, "_lookup_slow", args, nargs, kwnames,
                     "lookup(target_frame, source_frame, time=0, timeout=0.0)");
}

static PyMethodDef bufferbase_methods[] = {
    {"lookup", (PyCFunction)(void (*)(void))bufferbase_lookup, METH_FASTCALL | METH_KEYWORDS,
     "lookup(target_frame, source_frame, time=0, timeout=0.0) -> Transform\n\n"
     "The transform that maps points in source_frame into target_frame at time\n"
     "(integer nanoseconds or rclpy Time; 0 = latest common time)."},
    {"lookup_transform", (PyCFunction)(void (*)(void))bufferbase_lookup_transform, METH_FASTCALL | METH_KEYWORDS,
     "lookup_transform(target_frame, source_frame, time, timeout=None) -> geometry_msgs/TransformStamped\n\n"
     "tf2_ros's lookup_transform: the transform from source_frame into target_frame at time."},
    {NULL}};

static PyMemberDef bufferbase_members[] = {
    {"_reader", T_OBJECT, offsetof(BufferBaseObject, reader), 0, "the Reader lookups go to"}, {NULL}};

static PyTypeObject BufferBaseType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf._core.BufferBase",
    .tp_basicsize = sizeof(BufferBaseObject),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "C base of shmtf.Buffer: the lookup fast path.",
    .tp_new = PyType_GenericNew,
    .tp_dealloc = (destructor)bufferbase_dealloc,
    .tp_methods = bufferbase_methods,
    .tp_members = bufferbase_members,
};

/* ================================================================ Writer */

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

/* Lock the writer: every method below that touches the segment runs between these. */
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

static PyTypeObject WriterType = {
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

/* ================================================================ module */

/*
 * A capacity argument: an int in [lo, hi], or ValueError. ("I" would wrap 2^32 + 8 to 8 and
 * make a segment other than the one asked for.)
 */
static int capacity_arg(PyObject *o, void *out) {
    uint32_t *v = out;
    if (!PyLong_Check(o)) {
        PyErr_Format(PyExc_TypeError, "capacities must be int, not %.100s", Py_TYPE(o)->tp_name);
        return 0;
    }
    int overflow;
    long long x = PyLong_AsLongLongAndOverflow(o, &overflow);
    if (x == -1 && PyErr_Occurred()) return 0;
    if (overflow || x < 0 || x > (long long)UINT32_MAX) {
        PyErr_Format(PyExc_ValueError, "capacity %R is out of range", o);
        return 0;
    }
    *v = (uint32_t)x;
    return 1;
}

/* A cache time: int nanoseconds in (0, SHMTF_CACHE_TIME_MAX], or ValueError. */
static int cache_time_arg(PyObject *o, void *out) {
    int64_t *v = out;
    if (parse_stamp(o, v, "cache_time_ns") < 0) {
        if (!PyErr_ExceptionMatches(PyExc_OverflowError)) return 0;
        PyErr_Clear();
    } else if (*v > 0 && *v <= SHMTF_CACHE_TIME_MAX) {
        return 1;
    }
    PyErr_Format(PyExc_ValueError,
                 "cache_time_ns %R is out of range: it must be positive and fit a builtin_interfaces/Duration "
                 "(int32 seconds: at most %lld ns)", o, (long long)SHMTF_CACHE_TIME_MAX);
    return 0;
}

static PyObject *mod_format(PyObject *self, PyObject *args, PyObject *kw) {
    (void)self;
    static char *kwlist[] = {"buffer", "max_frames", "ring_capacity", "name_capacity", "cache_time_ns",
                             "incarnation", "pid", "created_ns", NULL};
    Py_buffer v;
    uint32_t mf, rc, nc;
    unsigned int pid;
    int64_t cache;
    unsigned long long inc, created;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "w*O&O&O&O&KIK", kwlist, &v, capacity_arg, &mf, capacity_arg, &rc,
                                     capacity_arg, &nc, cache_time_arg, &cache, &inc, &pid, &created))
        return NULL;
    const char *why = store_format(v.buf, (uint64_t)v.len, mf, rc, nc, cache, inc, pid, created);
    PyBuffer_Release(&v);
    if (why) {
        PyErr_SetString(PyExc_ValueError, why);
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *mod_segment_size(PyObject *self, PyObject *args) {
    (void)self;
    uint32_t mf, nc, rc;
    if (!PyArg_ParseTuple(args, "O&O&O&", capacity_arg, &mf, capacity_arg, &nc, capacity_arg, &rc)) return NULL;
    return PyLong_FromUnsignedLongLong(shmtf_segment_size(mf, nc, rc));
}

/* Set the state word of any mapped segment (used to mark a predecessor superseded). */
static PyObject *mod_set_state(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer v;
    unsigned int state;
    if (!PyArg_ParseTuple(args, "w*I", &v, &state)) return NULL;
    if (v.len >= (Py_ssize_t)(H_STATE + 4)) st32_rel((uint8_t *)v.buf + H_STATE, state);
    if (v.len >= (Py_ssize_t)SHMTF_HEADER_SIZE) notify_bump((uint8_t *)v.buf); /* wake its waiters */
    PyBuffer_Release(&v);
    Py_RETURN_NONE;
}

/* time_text(ns) -> tf2's displayTimePoint text ("%.6f" seconds), from the core (text.c). */
static PyObject *mod_time_text(PyObject *self, PyObject *arg) {
    (void)self;
    int64_t ns;
    if (parse_stamp(arg, &ns, "ns") < 0) return NULL;
    char buf[SHMTF_TIME_TEXT_MAX];
    shmtf_time_text(ns, buf);
    return PyUnicode_FromString(buf);
}

/* A str item of a frame mapping, as UTF-8 (NULL with an exception if missing or not a str). */
static const char *item_utf8(PyObject *f, const char *key, Py_ssize_t *len) {
    PyObject *v = PyMapping_GetItemString(f, key);
    if (!v) return NULL;
    const char *s = v == Py_None ? (*len = 0, "") : PyUnicode_AsUTF8AndSize(v, len);
    Py_DECREF(v); /* the UTF-8 copy lives as long as the str, which the mapping holds */
    return s;
}

static int item_i64(PyObject *f, const char *key, int64_t *out) {
    PyObject *v = PyMapping_GetItemString(f, key);
    if (!v) return -1;
    int rc = parse_stamp(v, out, key);
    Py_DECREF(v);
    return rc;
}

/* frames_yaml(frames) -> tf2's allFramesAsYAML of frame mappings (Reader.frames()' fields:
 * name, parent, authority, kind, count, newest_ns, oldest_ns), e.g. of a snapshot. */
static PyObject *mod_frames_yaml(PyObject *self, PyObject *arg) {
    (void)self;
    PyObject *seq = PySequence_Fast(arg, "frames must be a sequence of frame mappings");
    if (!seq) return NULL;
    strbuf_t b;
    sb_init(&b);
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n == 0) sb_puts(&b, "[]");
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *f = PySequence_Fast_GET_ITEM(seq, i);
        Py_ssize_t nl, pl, al, kl;
        int64_t count, newest, oldest;
        const char *name = item_utf8(f, "name", &nl);
        const char *parent = name ? item_utf8(f, "parent", &pl) : NULL;
        const char *auth = parent ? item_utf8(f, "authority", &al) : NULL;
        const char *kind = auth ? item_utf8(f, "kind", &kl) : NULL;
        if (!kind || item_i64(f, "count", &count) < 0 || item_i64(f, "newest_ns", &newest) < 0 ||
            item_i64(f, "oldest_ns", &oldest) < 0) {
            Py_DECREF(seq);
            sb_free(&b);
            return NULL;
        }
        uint32_t k = strcmp(kind, "dynamic") == 0  ? KIND_DYNAMIC
                     : strcmp(kind, "static") == 0 ? KIND_STATIC
                                                    : KIND_NONE;
        text_yaml_entry(&b, name, (size_t)nl, parent, (size_t)pl, auth, (size_t)al, k,
                        count < 0 ? 0 : (uint32_t)count, newest, oldest);
    }
    Py_DECREF(seq);
    PyObject *res = sb_unicode(&b);
    sb_free(&b);
    return res;
}

static PyMethodDef module_methods[] = {
    {"set_state", mod_set_state, METH_VARARGS, "set_state(buffer, state)"},
    {"time_text", mod_time_text, METH_O, "time_text(ns) -> tf2's time text (displayTimePoint, '%.6f' seconds)"},
    {"frames_yaml", mod_frames_yaml, METH_O,
     "frames_yaml(frames) -> tf2's allFramesAsYAML of frame mappings (as Reader.frames() gives)"},
    {"set_message_classes", mod_set_message_classes, METH_VARARGS,
     "set_message_classes(TransformStamped, Header, Time, Transform, Vector3, Quaternion)"},
    {"to_message", transform_to_message, METH_O, "to_message(Transform) -> geometry_msgs/TransformStamped"},
    {"format", (PyCFunction)(void (*)(void))mod_format, METH_VARARGS | METH_KEYWORDS,
     "format(buffer, max_frames, ring_capacity, name_capacity, cache_time_ns, incarnation, pid, created_ns)"},
    {"segment_size", mod_segment_size, METH_VARARGS, "segment_size(max_frames, name_capacity, ring_capacity)"},
    {NULL}};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "shmtf._core", "shmtf's C11 core.", -1,
                                       module_methods};

static int fetch(PyObject *errors, const char *name, PyObject **out) {
    *out = PyObject_GetAttrString(errors, name);
    return *out ? 0 : -1;
}

PyMODINIT_FUNC PyInit__core(void) {
    import_array();
    PyObject *errors = PyImport_ImportModule("shmtf.errors");
    if (!errors) return NULL;
    if (fetch(errors, "LookupException", &E_Lookup) || fetch(errors, "ConnectivityException", &E_Connectivity) ||
        fetch(errors, "ExtrapolationException", &E_Extrapolation) ||
        fetch(errors, "InvalidArgumentException", &E_InvalidArgument) ||
        fetch(errors, "SegmentCorruptError", &E_Corrupt) || fetch(errors, "SegmentContendedError", &E_Contended) ||
        fetch(errors, "SegmentSupersededError", &E_Superseded) ||
        fetch(errors, "SegmentVersionError", &E_Version) || fetch(errors, "MalformedMessageError", &E_Malformed)) {
        Py_DECREF(errors);
        return NULL;
    }
    Py_DECREF(errors);
    if (PyType_Ready(&TransformType) < 0 || PyType_Ready(&ReaderType) < 0 || PyType_Ready(&WriterType) < 0 ||
        PyType_Ready(&BufferBaseType) < 0)
        return NULL;
    struct {
        PyObject **slot;
        const char *text;
    } names[] = {{&S_nanoseconds, "nanoseconds"}, {&S_check_fields, "_check_fields"}, {&S_header, "_header"},
                 {&S_child_frame_id, "_child_frame_id"}, {&S_transform, "_transform"}, {&S_stamp, "_stamp"},
                 {&S_frame_id, "_frame_id"}, {&S_sec, "_sec"}, {&S_nanosec, "_nanosec"},
                 {&S_translation, "_translation"}, {&S_rotation, "_rotation"}, {&S_x, "_x"}, {&S_y, "_y"},
                 {&S_z, "_z"}, {&S_w, "_w"}};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (!(*names[i].slot = PyUnicode_InternFromString(names[i].text))) return NULL;
    PyObject *m = PyModule_Create(&moduledef);
    if (!m) return NULL;
    PyModule_AddObjectRef(m, "Transform", (PyObject *)&TransformType);
    PyModule_AddObjectRef(m, "Reader", (PyObject *)&ReaderType);
    PyModule_AddObjectRef(m, "Writer", (PyObject *)&WriterType);
    PyObject *api = PyCapsule_New((void *)&WRITER_API, SHMTF_WRITER_API_CAPSULE, NULL);
    if (!api || PyModule_AddObject(m, "writer_api", api) < 0) {
        Py_XDECREF(api);
        Py_DECREF(m);
        return NULL;
    }
    PyModule_AddObjectRef(m, "BufferBase", (PyObject *)&BufferBaseType);
    if (py_trust_init(m) < 0) return NULL; /* py_trust.c: the file-trust check */
#ifndef SHMTF_VERSION_STRING
#define SHMTF_VERSION_STRING "0.0.0"
#endif
    PyModule_AddStringConstant(m, "VERSION", SHMTF_VERSION_STRING); /* the VERSION file's */
    PyModule_AddIntConstant(m, "FORMAT_VERSION", SHMTF_FORMAT_VERSION);
    PyModule_AddIntConstant(m, "HEADER_SIZE", SHMTF_HEADER_SIZE);
    PyModule_AddIntConstant(m, "SAMPLE_SIZE", SHMTF_SAMPLE_SIZE);
    PyModule_AddIntConstant(m, "AUTHORITY_CAPACITY", SHMTF_AUTHORITY_CAPACITY);
    PyModule_AddIntConstant(m, "MAX_FRAMES_LIMIT", SHMTF_MAX_FRAMES_LIMIT);
    PyModule_AddIntConstant(m, "RING_CAPACITY_LIMIT", SHMTF_MAX_RING_LIMIT);
    PyModule_AddIntConstant(m, "NAME_CAPACITY_LIMIT", SHMTF_MAX_NAME_LIMIT);
    PyModule_AddObject(m, "STAMP_MIN", PyLong_FromLongLong(SHMTF_STAMP_MIN));
    PyModule_AddObject(m, "STAMP_MAX", PyLong_FromLongLong(SHMTF_STAMP_MAX));
    PyModule_AddObject(m, "CACHE_TIME_MAX", PyLong_FromLongLong(SHMTF_CACHE_TIME_MAX));
    PyModule_AddIntConstant(m, "STATE_INITIALIZING", STATE_INITIALIZING);
    PyModule_AddIntConstant(m, "STATE_OPEN", STATE_OPEN);
    PyModule_AddIntConstant(m, "STATE_CLOSED", STATE_CLOSED);
    PyModule_AddIntConstant(m, "STATE_SUPERSEDED", STATE_SUPERSEDED);
    PyModule_AddIntConstant(m, "CLOCK_SYSTEM", CLOCK_KIND_SYSTEM);
    PyModule_AddIntConstant(m, "CLOCK_SIM", CLOCK_KIND_SIM);
    PyObject *reasons = PyTuple_New(SHMTF_N_REASONS);
    for (int i = 0; reasons && i < SHMTF_N_REASONS; i++)
        PyTuple_SET_ITEM(reasons, i, PyUnicode_FromString(REASON_NAMES[i]));
    if (reasons) PyModule_AddObject(m, "REASONS", reasons);
    return m;
}
