/*
 * shmtf._core.BufferBase, the C base of shmtf.Buffer (its lookup fast path), and the
 * geometry_msgs/TransformStamped built in C that lookup_transform returns.
 */
#include "py_core.h"

#include <structmember.h>
#include <time.h>

#include "msgblank.h"
#include "timerange.h"

/*
 * The C base of shmtf.Buffer. Its lookup() answers the common call
 * (str, str, int time, no timeout) without entering Python code; everything
 * else (rclpy times, timeouts, a writer restart) goes to the Python method
 * _lookup_slow, which has the same signature (lookup_transform: _lookup_transform_slow).
 *
 * Why the slow path is called back by method name (the one place this base does so): what it
 * does is Python's (waiting with rclpy's clocks and futures, re-attaching after a writer
 * restart, rclpy times), and it lives in the subclass, which does not exist when this type is
 * made, so there is no function to hold instead; a method looked up on the instance, as
 * CPython's own bases look up an overridable hook such as dict's __missing__, is also what
 * lets a subclass override it. The names are SLOW_NAMES below, interned at import, and a
 * subclass without the method fails with AttributeError naming it.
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
static PyObject *MSG_CHECK[M_N]; /* each class's _check_fields value (msgblank.h), NULL: no such slot */
static PyObject *S_check_fields, *S_header, *S_child_frame_id, *S_transform, *S_stamp, *S_frame_id, *S_sec,
    *S_nanosec, *S_translation, *S_rotation, *S_x, *S_y, *S_z, *S_w;

PyObject *mod_set_message_classes(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *c[M_N];
    if (!PyArg_ParseTuple(args, "O!O!O!O!O!O!", &PyType_Type, &c[0], &PyType_Type, &c[1], &PyType_Type, &c[2],
                          &PyType_Type, &c[3], &PyType_Type, &c[4], &PyType_Type, &c[5]))
        return NULL;
    PyObject *check[M_N];
    for (int i = 0; i < M_N; i++) {
        if (msgblank_check_value(c[i], &check[i]) < 0) {
            while (i--) Py_XDECREF(check[i]);
            return NULL;
        }
    }
    for (int i = 0; i < M_N; i++) {
        Py_XSETREF(MSG_CHECK[i], check[i]);
        Py_XSETREF(MSG[i], Py_NewRef(c[i]));
    }
    Py_RETURN_NONE;
}

/* An instance without running __init__ (msgblank.h), fields set after. */
static PyObject *msg_new(int k) { return msgblank_new((PyTypeObject *)MSG[k], MSG_CHECK[k], S_check_fields); }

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

PyObject *transform_to_message(PyObject *self, PyObject *t) {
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

/* The subclass's slow paths (see the top of this file), interned by bufferbase_intern_names. */
enum { SLOW_LOOKUP, SLOW_LOOKUP_TRANSFORM, SLOW_N };
static const char *const SLOW_NAMES[SLOW_N] = {"_lookup_slow", "_lookup_transform_slow"};
static PyObject *S_slow[SLOW_N];

/* Forward a call the fast path does not take to the slow path `which`, of the same signature. */
static PyObject *call_slow(BufferBaseObject *b, int which, PyObject *const *args, Py_ssize_t nargs,
                           PyObject *kwnames, const char *usage) {
    Py_ssize_t nk = kwnames ? PyTuple_GET_SIZE(kwnames) : 0;
    if (nargs + nk > 4) {
        PyErr_Format(PyExc_TypeError, "%s: too many arguments", usage);
        return NULL;
    }
    PyObject *stack[5];
    stack[0] = (PyObject *)b;
    for (Py_ssize_t i = 0; i < nargs + nk; i++) stack[1 + i] = args[i];
    return PyObject_VectorcallMethod(S_slow[which], stack, (size_t)(nargs + 1), kwnames);
}

/* How often the fast path looks at an open segment's heartbeat: once every this many calls. */
#define GONE_CHECK_EVERY 64u

/* Whether the fast path must leave this call to Python because the segment's writer may be gone:
 * replaced (superseded: every call), or open with a stale heartbeat (crashed or hung: looked at
 * once every GONE_CHECK_EVERY calls, so the clock stays off the hot path, and the calls between
 * still answer from the segment). Python then decides what to read (reader/connection.py: a name
 * that now points at another file is re-attached, at most once a second); the writer of a closed
 * segment stopped cleanly, and a live one beats. The clock is the coarse monotonic one:
 * staleness is a matter of a second, its few milliseconds of resolution do not count. */
static int writer_may_be_gone(ReaderObject *r) {
    uint32_t state = ld32(r->seg.base + H_STATE);
    if (state == STATE_SUPERSEDED) return 1;
    if (state != STATE_OPEN || ++r->gone_check < GONE_CHECK_EVERY) return 0;
    r->gone_check = 0;
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC_COARSE, &ts);
    int64_t now = (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
    return now - (int64_t)ld64(r->seg.base + H_HEARTBEAT_NS) > SHMTF_WRITER_STALE_NS;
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
    if (!r->has_view || writer_may_be_gone(r)) return NOT_HANDLED;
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
    return call_slow(b, SLOW_LOOKUP_TRANSFORM, args, nargs, kwnames,
                     "lookup_transform(target_frame, source_frame, time, timeout=None)");
}
static PyObject *bufferbase_lookup(BufferBaseObject *b, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    PyObject *res = bufferbase_fast(b, args, nargs, kwnames);
    if (res != NOT_HANDLED) return res;
    return call_slow(b, SLOW_LOOKUP, args, nargs, kwnames,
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

PyTypeObject BufferBaseType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf._core.BufferBase",
    .tp_basicsize = sizeof(BufferBaseObject),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "C base of shmtf.Buffer: the lookup fast path.",
    .tp_new = PyType_GenericNew,
    .tp_dealloc = (destructor)bufferbase_dealloc,
    .tp_methods = bufferbase_methods,
    .tp_members = bufferbase_members,
};

int bufferbase_intern_names(void) {
    struct {
        PyObject **slot;
        const char *text;
    } names[] = {{&S_nanoseconds, "nanoseconds"}, {&S_check_fields, "_check_fields"}, {&S_header, "_header"},
                 {&S_child_frame_id, "_child_frame_id"}, {&S_transform, "_transform"}, {&S_stamp, "_stamp"},
                 {&S_frame_id, "_frame_id"}, {&S_sec, "_sec"}, {&S_nanosec, "_nanosec"},
                 {&S_translation, "_translation"}, {&S_rotation, "_rotation"}, {&S_x, "_x"}, {&S_y, "_y"},
                 {&S_z, "_z"}, {&S_w, "_w"}};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (!(*names[i].slot = PyUnicode_InternFromString(names[i].text))) return -1;
    for (int i = 0; i < SLOW_N; i++)
        if (!(S_slow[i] = PyUnicode_InternFromString(SLOW_NAMES[i]))) return -1;
    return 0;
}
