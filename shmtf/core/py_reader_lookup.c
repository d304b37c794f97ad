/*
 * shmtf._core.Reader's lookups: tf2's frame validation, lookup and lookup_full, canTransform
 * (tf2's answer and message, without raising), and the batches (lookup_many, transform_points).
 */
#include "py_core.h"

#include <time.h>

#include "query.h"
#include "timerange.h"

/* ---- a frame left mid-write (py_core.h) ---- */

_Thread_local int64_t contended_budget_ns = SHMTF_CONTENDED_NS;

int contended_again(ReaderObject *r, int64_t *since) {
    if (!PyErr_ExceptionMatches(E_Contended)) return 0;
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    int again = contended_wait(r, since);
    if (again == 0) PyErr_Restore(type, value, tb); /* spent: the busy frame's error stands */
    else {
        Py_XDECREF(type);
        Py_XDECREF(value);
        Py_XDECREF(tb);
    }
    return again > 0;
}

int contended_wait(ReaderObject *r, int64_t *since) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    int64_t now = (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
    if (*since == 0) *since = now - GIL_CONTENDED_NS; /* the walk has waited that long already */
    int64_t left = contended_budget_ns - (now - *since);
    if (left <= 0) return 0;
    struct timespec pause = {0, (long)(left < 1000000 ? left : 1000000)};
    Py_BEGIN_ALLOW_THREADS; /* nothing of the reader is touched while other threads run */
    nanosleep(&pause, NULL);
    Py_END_ALLOW_THREADS;
    return reader_check_state(r) < 0 ? -1 : 1;
}

PyObject *contended_false(void) {
    if (!PyErr_ExceptionMatches(E_Contended)) return NULL;
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    PyObject *msg = value ? PyObject_Str(value) : NULL;
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return msg ? Py_BuildValue("(ON)", Py_False, msg) : NULL;
}

/* tf2 BufferCore::validateFrameId; returns the id, or 0 with an exception set */
uint32_t validate_frame(ReaderObject *r, PyObject *name, const char *arg) {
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

/* time 0's answer is a stamp read back from the segment: one no writer stores is damage. */
static int latest_in_range(ReaderObject *r, uint32_t tid, uint32_t sid, int64_t time, int64_t time_out) {
    if (time != 0 || stamp_in_range(time_out)) return 0;
    PyErr_Format(E_Corrupt, "corrupt segment: the latest common time of '%s' and '%s' is %lld ns, which a "
                 "ROS time cannot carry", reader_name(r, tid), reader_name(r, sid), (long long)time_out);
    return -1;
}

/* lookup_one on the reader's own context after the walk met a busy frame: sleep without the
 * GIL and walk again, names validated again, until the budget is spent (py_core.h). */
__attribute__((noinline)) static int lookup_contended(ReaderObject *r, PyObject *target, PyObject *source,
                                                      int64_t time, xform_t *out, int64_t *time_out,
                                                      walk_err_t err, uint32_t tid, uint32_t sid) {
    for (int64_t since = 0;;) {
        int again = contended_wait(r, &since);
        if (again < 0) return -1;
        if (!again) {
            raise_walk(r, &err, tid, sid);
            return -1;
        }
        walk_ctx_refresh(&r->ctx);
        if (!(tid = validate_frame(r, target, "lookupTransform argument target_frame")) ||
            !(sid = validate_frame(r, source, "lookupTransform argument source_frame")))
            return -1;
        if (shmtf_lookup(&r->ctx, tid, sid, time, out, time_out, &err) == WALK_OK)
            return latest_in_range(r, tid, sid, time, *time_out);
        if (err.code != WALK_CONTENDED) {
            raise_walk(r, &err, tid, sid);
            return -1;
        }
    }
}

/* ctx is the reader's own (r->ctx: a busy frame is waited out here) or a caller's (its
 * caller retries: the context may be stale after a wait without the GIL). */
static int lookup_one(ReaderObject *r, walk_ctx_t *ctx, PyObject *target, PyObject *source, int64_t time,
                      xform_t *out, int64_t *time_out) {
    uint32_t tid = validate_frame(r, target, "lookupTransform argument target_frame");
    if (!tid) return -1;
    uint32_t sid = validate_frame(r, source, "lookupTransform argument source_frame");
    if (!sid) return -1;
    walk_err_t err;
    if (shmtf_lookup(ctx, tid, sid, time, out, time_out, &err) != WALK_OK) {
        if (err.code == WALK_CONTENDED && ctx == &r->ctx)
            return lookup_contended(r, target, source, time, out, time_out, err, tid, sid);
        raise_walk(r, &err, tid, sid);
        return -1;
    }
    return latest_in_range(r, tid, sid, time, *time_out);
}

int lookup_leg(ReaderObject *r, walk_ctx_t *ctx, PyObject *target, PyObject *source, int64_t time, xform_t *out) {
    int64_t t_out;
    if (same_name(target, source)) {
        xform_identity(out);
        return 0;
    }
    return lookup_one(r, ctx, target, source, time, out, &t_out);
}

/* lookup(target, source, time) once the time is known; the reader's state is checked by the caller. */
PyObject *lookup_at(ReaderObject *r, PyObject *target, PyObject *source, int64_t time) {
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

PyObject *reader_lookup(ReaderObject *r, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "lookup(target_frame, source_frame, time_ns)");
        return NULL;
    }
    int64_t time;
    if (reader_check_state(r) < 0 || parse_lookup_time(args[2], &time, "time", NULL) != 0) return NULL;
    return lookup_at(r, args[0], args[1], time);
}

static PyObject *lookup_full_once(ReaderObject *r, PyObject *args);

/* tf2 lookupTransform(target, target_time, source, source_time, fixed) */
PyObject *reader_lookup_full(ReaderObject *r, PyObject *args) {
    for (int64_t since = 0;;) {
        PyObject *res = lookup_full_once(r, args);
        if (res || !contended_again(r, &since)) return res;
    }
}

static PyObject *lookup_full_once(ReaderObject *r, PyObject *args) {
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

static PyObject *can_transform_once(ReaderObject *r, PyObject *args);
static PyObject *can_transform_full_once(ReaderObject *r, PyObject *args);

/* tf2 BufferCore::canTransform: (ok, error message) without raising tf2 errors. */
PyObject *reader_can_transform(ReaderObject *r, PyObject *args) {
    for (int64_t since = 0;;) {
        PyObject *res = can_transform_once(r, args);
        if (res || !contended_again(r, &since)) return res ? res : contended_false();
    }
}

/* tf2 BufferCore::canTransform with a fixed frame. */
PyObject *reader_can_transform_full(ReaderObject *r, PyObject *args) {
    for (int64_t since = 0;;) {
        PyObject *res = can_transform_full_once(r, args);
        if (res || !contended_again(r, &since)) return res ? res : contended_false();
    }
}

static PyObject *can_transform_once(ReaderObject *r, PyObject *args) {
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

static PyObject *can_transform_full_once(ReaderObject *r, PyObject *args) {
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
    if (r->ov) {
        reader_walk_init(r, &ctx, &lctx); /* keeps the GIL: the overlay tables are the reader's */
    } else {
        walk_ctx_init(&ctx, &seg);
        ctx.contended_ns = contended_budget_ns; /* without the GIL */
    }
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

/* A batch without an overlay runs without the GIL: the walk itself waits out a busy frame for
 * the thread's whole budget. With one it holds the GIL, and retries as the scalar calls do. */
static PyObject *batch_retried(ReaderObject *r, PyObject *args, int mode) {
    if (!r->ov) return batch(r, args, mode);
    for (int64_t since = 0;;) {
        PyObject *res = batch(r, args, mode);
        if (res || !contended_again(r, &since)) return res;
    }
}

PyObject *reader_lookup_many(ReaderObject *r, PyObject *args) { return batch_retried(r, args, 0); }
PyObject *reader_transform_points(ReaderObject *r, PyObject *args) { return batch_retried(r, args, 1); }
