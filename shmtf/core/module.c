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
#include <pthread.h>
#include <stdlib.h>
#include <time.h>

#include "batch.h"
#include "lookup.h"
#include "store.h"
#include "writer_api.h"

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
    walk_ctx_t ctx;  /* cursors kept across scalar lookups (used under the GIL only) */
    /* The batch kernel's buffers, kept across calls (a fresh 100 kB+ allocation is a fresh
     * mmap, paid again in page faults); one thread at a time owns them, others allocate. */
    batch_plan_t *plan;
    atomic_int plan_busy;
    /* Name -> id for the last names looked up, keyed by the str object (held): a node passes
     * the same strings again and again. Ids of a reader never change (names only get added). */
    PyObject *nc_name[NAME_CACHE];
    uint32_t nc_id[NAME_CACHE];
} ReaderObject;

static int reader_refresh(ReaderObject *r) {
    uint32_t fc = ld32_acq(r->seg.base + H_FRAME_COUNT);
    if (fc > r->seg.max_frames) {
        PyErr_Format(E_Corrupt, "corrupt segment: frame count %u exceeds the capacity %u", fc, r->seg.max_frames);
        return -1;
    }
    for (uint32_t id = (uint32_t)PyList_GET_SIZE(r->ids) + 1; id <= fc; id++) {
        const uint8_t *fr = seg_frame(&r->seg, id - 1);
        uint32_t n = ld32(fr + F_NAME_LEN);
        if (n > r->seg.name_capacity) {
            PyErr_Format(E_Corrupt, "corrupt segment: frame %u has a name length of %u bytes (capacity %u)", id, n,
                         r->seg.name_capacity);
            return -1;
        }
        PyObject *name = PyUnicode_DecodeUTF8((const char *)fr + F_NAME, n, "strict");
        if (!name) {
            PyErr_Clear();
            PyErr_Format(E_Corrupt, "corrupt segment: frame %u has a name that is not UTF-8", id);
            return -1;
        }
        PyUnicode_InternInPlace(&name); /* the dict then matches a caller's literal by identity */
        PyObject *idv = PyLong_FromUnsignedLong(id);
        int rc = idv ? PyDict_SetItem(r->names, name, idv) : -1;
        if (rc == 0) rc = PyList_Append(r->ids, name);
        Py_XDECREF(idv);
        Py_DECREF(name);
        if (rc < 0) return -1;
    }
    return 0;
}

/* frame id of a name, 0 if unknown, -1 on error */
static long reader_find(ReaderObject *r, PyObject *name) {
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
    if (id == 0) return "NO_PARENT";
    if (id > (uint32_t)PyList_GET_SIZE(r->ids) && reader_refresh(r) < 0) {
        PyErr_Clear();
        return "?";
    }
    if (id > (uint32_t)PyList_GET_SIZE(r->ids)) return "?";
    const char *s = PyUnicode_AsUTF8(PyList_GET_ITEM(r->ids, id - 1));
    return s ? s : "?";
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
        PyErr_Format(E_InvalidArgument,
                     "Invalid argument \"\" passed to %s - in tf2 frame_ids cannot be empty", arg);
        return 0;
    }
    if (PyUnicode_READ_CHAR(name, 0) == '/') {
        PyErr_Format(E_InvalidArgument,
                     "Invalid argument \"%U\" passed to %s - in tf2 frame_ids cannot start with a '/'", name, arg);
        return 0;
    }
    long id = reader_find(r, name);
    if (id < 0) return 0;
    if (id == 0) {
        PyErr_Format(E_Lookup, "\"%U\" passed to %s does not exist. ", name, arg);
        return 0;
    }
    Py_INCREF(name);
    Py_XSETREF(r->nc_name[slot], name);
    r->nc_id[slot] = (uint32_t)id;
    return (uint32_t)id;
}

static PyObject *all_frames_as_string(ReaderObject *r);

/* tf2 displayTimePoint: "%.6f" of durationToSec, i.e. whole seconds + 1e-9 * the nanoseconds left
 * (C's % truncates towards zero, as std::chrono's does). Not ns / 1e9: the two round differently. */
static double tf2_seconds(int64_t ns) {
    int64_t nsec = ns % 1000000000LL;
    return (double)((ns - nsec) / 1000000000LL) + 1e-9 * (double)nsec;
}
static void format_seconds(char *buf, size_t n, int64_t ns) { snprintf(buf, n, "%.6f", tf2_seconds(ns)); }

/* The tf2 message for a failed walk, as a new str; exception class in *cls. */
static PyObject *walk_message(ReaderObject *r, const walk_err_t *e, uint32_t target, uint32_t source,
                              PyObject **cls) {
    char a[64], b[64];
    switch (e->code) {
    case WALK_LOOP: {
        *cls = E_Lookup;
        PyObject *all = all_frames_as_string(r);
        if (!all) return NULL;
        PyObject *m = PyUnicode_FromFormat("The tf tree is invalid because it contains a loop.\n%U\n", all);
        Py_DECREF(all);
        return m;
    }
    case WALK_CONNECTIVITY:
        *cls = E_Connectivity;
        return PyUnicode_FromFormat("Could not find a connection between '%s' and '%s' because they are not part "
                                    "of the same tree.Tf has two or more unconnected trees.",
                                    reader_name(r, target), reader_name(r, source));
    case WALK_EXTRAPOLATION: {
        *cls = E_Extrapolation;
        format_seconds(a, sizeof a, e->t0);
        format_seconds(b, sizeof b, e->t1);
        const char *chain = ", when looking up transform from frame [%s] to frame [%s]";
        char head[256];
        if (e->gd == GD_EXTRAP_ONLY)
            snprintf(head, sizeof head, "Lookup would require extrapolation at time %s, but only time %s is in the buffer", a, b);
        else if (e->gd == GD_EXTRAP_FUTURE)
            snprintf(head, sizeof head, "Lookup would require extrapolation into the future.  Requested time %s but the latest data is at time %s", a, b);
        else if (e->gd == GD_EXTRAP_PAST)
            snprintf(head, sizeof head, "Lookup would require extrapolation into the past.  Requested time %s but the earliest data is at time %s", a, b);
        else
            head[0] = '\0';
        PyObject *h = PyUnicode_FromString(head);
        PyObject *t = h ? PyUnicode_FromFormat(chain, reader_name(r, source), reader_name(r, target)) : NULL;
        PyObject *m = t ? PyUnicode_Concat(h, t) : NULL;
        Py_XDECREF(h);
        Py_XDECREF(t);
        return m;
    }
    case WALK_CORRUPT:
        *cls = E_Corrupt;
        return PyUnicode_FromFormat("corrupt segment: frame '%s' (id %u) has an index or length out of range",
                                    reader_name(r, e->frame), e->frame);
    default:
        *cls = E_Contended;
        return PyUnicode_FromFormat("frame '%s' stayed locked by the writer for %d ms; the writer died in the "
                                    "middle of a write (a restarted writer replaces the segment)",
                                    reader_name(r, e->frame), (int)(SHMTF_CONTENDED_NS / 1000000));
    }
}

static void raise_walk(ReaderObject *r, const walk_err_t *e, uint32_t target, uint32_t source) {
    PyObject *cls = NULL;
    PyObject *m = walk_message(r, e, target, source, &cls);
    if (m) {
        PyErr_SetObject(cls, m);
        Py_DECREF(m);
    }
}

static int reader_init(ReaderObject *r, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"buffer", NULL};
    PyObject *buf;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O", kwlist, &buf)) return -1;
    if (PyObject_GetBuffer(buf, &r->view, PyBUF_SIMPLE) < 0) return -1;
    r->has_view = 1;
    uint32_t version = 0;
    const char *why = seg_validate(&r->seg, r->view.buf, (uint64_t)r->view.len, &version);
    if (why) {
        if (why == SEG_ERR_VERSION)
            PyErr_Format(E_Version, "segment has format version %u; this shmtf reads version %u", version,
                         SHMTF_FORMAT_VERSION);
        else
            PyErr_Format(E_Corrupt, "not a usable shmtf segment: %s", why);
        return -1;
    }
    walk_ctx_init(&r->ctx, &r->seg);
    r->names = PyDict_New();
    r->ids = PyList_New(0);
    if (!r->names || !r->ids) return -1;
    return reader_refresh(r);
}

static void reader_dealloc(ReaderObject *r) {
    for (int i = 0; i < NAME_CACHE; i++) Py_XDECREF(r->nc_name[i]);
    if (r->plan) {
        batch_plan_free(r->plan);
        free(r->plan);
    }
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

/* The stamp tf2 gives an identity lookup (target == source): at time 0, the frame's latest. */
static int identity_time(ReaderObject *r, PyObject *frame, int64_t time, int64_t *out) {
    *out = time;
    if (time != 0) return 0;
    long id = reader_find(r, frame);
    if (id < 0) return -1;
    if (id > 0) {
        walk_ctx_t ctx;
        walk_ctx_init(&ctx, &r->seg);
        uint32_t parent;
        int64_t latest;
        if (frame_latest(&ctx, (uint32_t)id, &latest, &parent) == GD_OK) *out = latest;
    }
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
    return 0;
}

/* lookup(target, source, time) once the time is known; the reader's state is checked by the caller. */
static PyObject *lookup_at(ReaderObject *r, PyObject *target, PyObject *source, int64_t time) {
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
    if (reader_check_state(r) < 0 || parse_stamp(args[2], &time, "time") < 0) return NULL;
    return lookup_at(r, args[0], args[1], time);
}

/* tf2 lookupTransform(target, target_time, source, source_time, fixed) */
static PyObject *reader_lookup_full(ReaderObject *r, PyObject *args) {
    PyObject *target, *tt_o, *source, *st_o, *fixed;
    if (!PyArg_ParseTuple(args, "OOOOO", &target, &tt_o, &source, &st_o, &fixed)) return NULL;
    int64_t tt, st;
    if (reader_check_state(r) < 0 || parse_stamp(tt_o, &tt, "target_time") < 0 ||
        parse_stamp(st_o, &st, "source_time") < 0)
        return NULL;
    if (!validate_frame(r, target, "lookupTransform argument target_frame") ||
        !validate_frame(r, source, "lookupTransform argument source_frame") ||
        !validate_frame(r, fixed, "lookupTransform argument fixed_frame"))
        return NULL;
    walk_ctx_t ctx;
    walk_ctx_init(&ctx, &r->seg);
    xform_t a, b, out;
    int64_t ta, tb;
    if (PyUnicode_Compare(fixed, source) == 0) {
        xform_identity(&a);
        if (identity_time(r, source, st, &ta) < 0) return NULL;
    } else if (lookup_one(r, &ctx, fixed, source, st, &a, &ta) < 0) {
        return NULL;
    }
    if (PyUnicode_Compare(target, fixed) == 0) {
        xform_identity(&b);
        if (identity_time(r, target, tt, &tb) < 0) return NULL;
    } else if (lookup_one(r, &ctx, target, fixed, tt, &b, &tb) < 0) {
        return NULL;
    }
    (void)ta;
    xform_compose(&b, &a, &out);
    return transform_new_from(&out, tb, target, source);
}

/* tf2's frame checks for canTransform: the id, or 0 and the message tf2 puts in error_msg. */
static uint32_t validate_quiet(ReaderObject *r, PyObject *name, const char *arg, PyObject **msg) {
    const char *why = NULL;
    long id = 0;
    if (PyUnicode_GET_LENGTH(name) == 0) {
        why = "in tf2 frame_ids cannot be empty";
    } else if (PyUnicode_READ_CHAR(name, 0) == '/') {
        why = "in tf2 frame_ids cannot start with a '/'";
    } else {
        id = reader_find(r, name);
        if (id < 0) return 0;
        if (id == 0) why = "frame does not exist";
    }
    if (why) *msg = PyUnicode_FromFormat("Invalid frame ID \"%U\" passed to %s - %s", name, arg, why);
    return (uint32_t)id;
}

/* tf2 canTransformInternal for two valid ids: (ok, message) as a new tuple, NULL on error. */
static PyObject *can_walk(ReaderObject *r, uint32_t tid, uint32_t sid, int64_t time) {
    if (tid == sid) return Py_BuildValue("(Os)", Py_True, "");
    walk_ctx_t ctx;
    walk_ctx_init(&ctx, &r->seg);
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
    if (reader_check_state(r) < 0 || parse_stamp(time_o, &time, "time") < 0) return NULL;
    if (PyUnicode_Compare(target, source) == 0) return Py_BuildValue("(Os)", Py_True, "");
    PyObject *msg = NULL;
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
    if (reader_check_state(r) < 0 || parse_stamp(tt_o, &tt, "target_time") < 0 ||
        parse_stamp(st_o, &st, "source_time") < 0)
        return NULL;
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
    if (PyObject_GetBuffer(r->view.obj, &hold, PyBUF_SIMPLE) < 0) goto out;
    seg_t seg = r->seg;
    walk_ctx_t ctx;
    walk_ctx_init(&ctx, &seg);
    walk_err_t err = {.code = WALK_OK};
    Py_ssize_t failed = -1;
    double *oa = av.buf, *ob = bv.buf;
    Py_ssize_t done = 0; /* stamps the batch kernel answered */
    Py_BEGIN_ALLOW_THREADS;
    xform_t x;
    int64_t t_out, prev = 0;
    int have_prev = 0;
    Py_ssize_t steps = mode ? n : ns;
    /* Many stamps: walk the chain once for the whole batch when its shape cannot change. */
    if (!identity && ns >= BATCH_MIN_STAMPS) {
        int64_t tmin, tmax;
        int sorted;
        int zero = batch_scan(stamps, (size_t)ns, &tmin, &tmax, &sorted);
        int mine = !atomic_exchange_explicit(&r->plan_busy, 1, memory_order_acquire);
        batch_plan_t *plan = mine ? r->plan : NULL;
        if (!plan && (plan = malloc(sizeof *plan)) != NULL) {
            batch_plan_init(plan);
            if (mine) r->plan = plan;
        }
        if (plan && !zero && batch_plan(&ctx, tid, sid, tmin, tmax, (size_t)ns, plan)) {
            batch_run(plan, stamps, (size_t)ns, sorted, mode, mode ? NULL : oa, mode ? NULL : ob,
                      mode ? oa : NULL, mode ? ob : NULL);
            done = steps;
        }
        if (mine) {
            batch_plan_trim(plan, BATCH_KEEP_BYTES);
            atomic_store_explicit(&r->plan_busy, 0, memory_order_release);
        } else if (plan) {
            batch_plan_free(plan);
            free(plan);
        }
    }
    for (Py_ssize_t i = done; i < steps; i++) {
        int64_t stamp = stamps[ns == 1 ? 0 : i];
        if (!have_prev || stamp != prev) {
            if (identity) {
                xform_identity(&x);
            } else if (shmtf_lookup(&ctx, tid, sid, stamp, &x, &t_out, &err) != WALK_OK) {
                failed = i;
                break;
            }
            prev = stamp;
            have_prev = 1;
        }
        if (mode == 0) {
            memcpy(oa + 3 * i, x.t, sizeof x.t);
            memcpy(ob + 4 * i, x.q, sizeof x.q);
        } else {
            xform_apply(&x, oa + 3 * i, ob + 3 * i);
        }
    }
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&hold);
    if (failed >= 0) {
        raise_walk(r, &err, tid, sid);
        goto out;
    }
    result = PyBool_FromLong(done > 0); /* whether the batch kernel answered (tests, benches) */
out:
    PyBuffer_Release(&sv);
    PyBuffer_Release(&av);
    PyBuffer_Release(&bv);
    return result;
}

static PyObject *reader_lookup_many(ReaderObject *r, PyObject *args) { return batch(r, args, 0); }
static PyObject *reader_transform_points(ReaderObject *r, PyObject *args) { return batch(r, args, 1); }

static PyObject *all_frames_as_string(ReaderObject *r) {
    if (reader_refresh(r) < 0) return NULL;
    PyObject *parts = PyList_New(0);
    if (!parts) return NULL;
    walk_ctx_t ctx;
    walk_ctx_init(&ctx, &r->seg);
    uint32_t fc = (uint32_t)PyList_GET_SIZE(r->ids);
    for (uint32_t id = 1; id <= fc; id++) {
        int64_t stamp;
        uint32_t parent;
        int gd = frame_latest(&ctx, id, &stamp, &parent);
        if (gd == GD_NO_CACHE) continue;
        if (gd != GD_OK) parent = 0;
        PyObject *line = PyUnicode_FromFormat("Frame %U exists with parent %s.\n", PyList_GET_ITEM(r->ids, id - 1),
                                              reader_name(r, parent));
        if (!line || PyList_Append(parts, line) < 0) {
            Py_XDECREF(line);
            Py_DECREF(parts);
            return NULL;
        }
        Py_DECREF(line);
    }
    PyObject *empty = PyUnicode_FromString("");
    PyObject *res = empty ? PyUnicode_Join(empty, parts) : NULL;
    Py_XDECREF(empty);
    Py_DECREF(parts);
    return res;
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
    PyObject *parent = fi->count ? PyUnicode_FromString(reader_name(r, nw->parent)) : Py_NewRef(Py_None);
    if (!parent) {
        Py_DECREF(auth);
        return NULL;
    }
    static const char *kinds[] = {"none", "dynamic", "static"};
    return Py_BuildValue("{sOsNsssIsLsLsNsKsK}", "name", PyList_GET_ITEM(r->ids, id - 1), "parent", parent, "kind",
                         kinds[fi->kind], "count", fi->count, "newest_ns", (long long)nw->stamp, "oldest_ns",
                         (long long)fi->oldest.stamp, "authority", auth, "inserts",
                         (unsigned long long)fi->inserts, "last_insert_mono_ns", (unsigned long long)fi->last_insert_ns);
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
        frame_info_t fi;
        int gd = frame_read_info(&r->seg, id, &fi);
        if (gd != GD_OK) {
            walk_err_t e = {.code = gd == GD_CORRUPT ? WALK_CORRUPT : WALK_CONTENDED, .frame = id};
            raise_walk(r, &e, 0, 0);
            Py_DECREF(list);
            return NULL;
        }
        if (gd == GD_OK && fi.kind != KIND_NONE && fi.count && !(fi.newest.parent <= fc)) {
            reader_refresh(r);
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
        PyObject *t = Py_BuildValue("(Ls(ddd)(dddd))", (long long)s->stamp, reader_name(r, s->parent), s->t[0],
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
        "{sIsKsIsIsIsIsLsKsIsIsKsKsLsIsIsKsKsKsKsN}", "format_version", ld32(b + H_VERSION), "segment_size",
        (unsigned long long)ld64(b + H_SEGMENT_SIZE), "max_frames", ld32(b + H_MAX_FRAMES), "ring_capacity",
        ld32(b + H_RING_CAPACITY), "name_capacity", ld32(b + H_NAME_CAPACITY), "frame_stride",
        ld32(b + H_FRAME_STRIDE), "cache_time_ns", (long long)ld64(b + H_CACHE_TIME), "incarnation",
        (unsigned long long)ld64(b + H_INCARNATION), "writer_pid", ld32(b + H_WRITER_PID), "state",
        ld32_acq(b + H_STATE), "created_realtime_ns", (unsigned long long)ld64(b + H_CREATED_NS),
        "heartbeat_mono_ns", (unsigned long long)ld64(b + H_HEARTBEAT_NS), "writer_time_ns",
        (long long)ld64(b + H_WRITER_TIME_NS), "clock_kind", ld32(b + H_CLOCK_KIND), "frame_count",
        ld32_acq(b + H_FRAME_COUNT), "stored", (unsigned long long)ld64(b + H_STORED), "overwritten",
        (unsigned long long)ld64(b + H_OVERWRITTEN), "clears", (unsigned long long)ld64(b + H_CLEARS), "messages",
        (unsigned long long)ld64(b + H_MESSAGES), "rejected", rej);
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
    {"all_frames_as_string", (PyCFunction)reader_all_frames_as_string, METH_NOARGS, NULL},
    {"frames", (PyCFunction)reader_frames, METH_NOARGS, "per-frame bookkeeping, in frame id order"},
    {"samples", (PyCFunction)reader_samples, METH_O, "samples(name) -> [(stamp, parent, t, q)], oldest first"},
    {"header", (PyCFunction)reader_header, METH_NOARGS, "the header fields as a dict"},
    {"frame_names", (PyCFunction)reader_names, METH_NOARGS, "frame names in id order"},
    {"state", (PyCFunction)reader_state, METH_NOARGS, "writer state word"},
    {"clock", (PyCFunction)reader_clock, METH_NOARGS, "(heartbeat_mono_ns, writer_time_ns, clock_kind)"},
    {"release", (PyCFunction)reader_release, METH_NOARGS, "drop the buffer; the reader is unusable after"},
    {"notify_word", (PyCFunction)reader_notify_word, METH_NOARGS, "the header's notify word"},
    {"wait_notify", (PyCFunction)reader_wait_notify, METH_VARARGS,
     "wait_notify(last, timeout_ns) -> word: sleep until the notify word differs from last"},
    {NULL}};

static PyGetSetDef reader_getset[] = {{"incarnation", (getter)reader_incarnation, NULL, NULL, NULL}, {NULL}};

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

static int writer_init(WriterObject *w, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"buffer", NULL};
    PyObject *buf;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O", kwlist, &buf)) return -1;
    if (!w->mu_ready) {
        pthread_mutex_init(&w->mu, NULL);
        w->mu_ready = 1;
    }
    if (w->has_view) {
        PyErr_SetString(PyExc_ValueError, "writer is already initialised");
        return -1;
    }
    if (PyObject_GetBuffer(buf, &w->view, PyBUF_WRITABLE) < 0) return -1;
    w->has_view = 1;
    const char *why = store_open(&w->st, w->view.buf, (uint64_t)w->view.len);
    if (why) {
        PyErr_Format(E_Corrupt, "cannot write this segment: %s", why);
        return -1;
    }
    return 0;
}

static void writer_dealloc(WriterObject *w) {
    store_release(&w->st);
    if (w->has_view) PyBuffer_Release(&w->view);
    if (w->mu_ready) pthread_mutex_destroy(&w->mu);
    Py_TYPE(w)->tp_free((PyObject *)w);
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
    in.parent = PyUnicode_AsUTF8AndSize(args[0], &pl);
    if (!in.parent) return NULL;
    in.child = PyUnicode_AsUTF8AndSize(args[1], &cl);
    if (!in.child) return NULL;
    in.parent_len = (size_t)pl;
    in.child_len = (size_t)cl;
    if (parse_stamp(args[2], &in.stamp, "stamp_ns") < 0) return NULL;
    for (int i = 0; i < 3; i++) {
        in.t[i] = PyFloat_AsDouble(args[3 + i]);
        if (in.t[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    for (int i = 0; i < 4; i++) {
        in.q[i] = PyFloat_AsDouble(args[6 + i]);
        if (in.q[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    int is_static = PyObject_IsTrue(args[10]);
    const char *auth = PyUnicode_AsUTF8AndSize(args[11], &al);
    if (is_static < 0 || !auth) return NULL;
    uint32_t all;
    writer_lock(w);
    if (!w->has_view) {
        writer_unlock(w);
        (void)writer_ok(w); /* sets the "released" error */
        return NULL;
    }
    int reason = store_set(&w->st, &in, is_static, auth, (size_t)al, mono_ns(), &all);
    if (reason == R_STORED) ingest_notify(&w->st);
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
    PyObject *rejects;
    if (!PyArg_ParseTuple(args, "y*ps#O!", &data, &is_static, &auth, &al, &PyList_Type, &rejects)) return NULL;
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

static PyObject *writer_heartbeat(WriterObject *w, PyObject *args) {
    long long ros_now;
    unsigned int clock_kind;
    if (!PyArg_ParseTuple(args, "LI", &ros_now, &clock_kind)) return NULL;
    writer_lock(w);
    if (w->has_view) {
        uint8_t *b = w->st.seg.base;
        st64(b + H_WRITER_TIME_NS, (uint64_t)ros_now);
        st32(b + H_CLOCK_KIND, clock_kind);
        st64_rel(b + H_HEARTBEAT_NS, mono_ns());
    }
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
        ingest_notify(&w->st); /* waiting readers see the writer close */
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
};

/* ================================================================ module */

static PyObject *mod_format(PyObject *self, PyObject *args, PyObject *kw) {
    (void)self;
    static char *kwlist[] = {"buffer", "max_frames", "ring_capacity", "name_capacity", "cache_time_ns",
                             "incarnation", "pid", "created_ns", NULL};
    Py_buffer v;
    unsigned int mf, rc, nc, pid;
    long long cache;
    unsigned long long inc, created;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "w*IIILKIK", kwlist, &v, &mf, &rc, &nc, &cache, &inc, &pid, &created))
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
    unsigned int mf, nc, rc;
    if (!PyArg_ParseTuple(args, "III", &mf, &nc, &rc)) return NULL;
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

static PyMethodDef module_methods[] = {
    {"set_state", mod_set_state, METH_VARARGS, "set_state(buffer, state)"},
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
    PyModule_AddIntConstant(m, "FORMAT_VERSION", SHMTF_FORMAT_VERSION);
    PyModule_AddIntConstant(m, "HEADER_SIZE", SHMTF_HEADER_SIZE);
    PyModule_AddIntConstant(m, "SAMPLE_SIZE", SHMTF_SAMPLE_SIZE);
    PyModule_AddIntConstant(m, "AUTHORITY_CAPACITY", SHMTF_AUTHORITY_CAPACITY);
    PyModule_AddIntConstant(m, "STATE_INITIALIZING", STATE_INITIALIZING);
    PyModule_AddIntConstant(m, "STATE_OPEN", STATE_OPEN);
    PyModule_AddIntConstant(m, "STATE_CLOSED", STATE_CLOSED);
    PyModule_AddIntConstant(m, "STATE_SUPERSEDED", STATE_SUPERSEDED);
    PyObject *reasons = PyTuple_New(SHMTF_N_REASONS);
    for (int i = 0; reasons && i < SHMTF_N_REASONS; i++)
        PyTuple_SET_ITEM(reasons, i, PyUnicode_FromString(REASON_NAMES[i]));
    if (reasons) PyModule_AddObject(m, "REASONS", reasons);
    return m;
}
