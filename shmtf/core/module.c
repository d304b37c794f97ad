/*
 * shmtf._core: the Python face of the C core. This file is the module: its functions (format,
 * segment_size, set_state, time_text, frames_yaml, and the message builder's two), its method
 * table, the constants it exports, and its init, which fetches the exception classes of
 * shmtf.errors (so that C and Python raise the same types) and readies the types:
 *
 *   Transform   a looked-up transform (py_transform.c)
 *   Reader      lookups over a read-only mapping (py_reader*.c, py_overlay.c, py_buffercore.c)
 *   BufferBase  the C base of shmtf.Buffer (py_bufferbase.c)
 *   Writer      the single writer's inserts (py_writer.c)
 *
 * py_core.h lists what the files share.
 */
#include "py_core.h"

#define PY_ARRAY_UNIQUE_SYMBOL SHMTF_NUMPY_API
#include <numpy/arrayobject.h>

#include "ingest.h"
#include "liveness.h"
#include "store.h"
#include "text.h"
#include "timerange.h"
#include "py_trust.h"

PyObject *E_Lookup, *E_Connectivity, *E_Extrapolation, *E_InvalidArgument, *E_Corrupt, *E_Contended, *E_Superseded,
    *E_Version, *E_Malformed;

static const char *const REASON_NAMES[SHMTF_N_REASONS] = {
    "stored", "TF_SELF_TRANSFORM", "TF_NO_CHILD_FRAME_ID", "TF_NO_FRAME_ID", "TF_NAN_INPUT",
    "TF_DENORMALIZED_QUATERNION", "TF_OLD_DATA", "TF_FRAME_CAPACITY", "TF_NAME_TOO_LONG", "TF_DUPLICATE",
    "TF_MALFORMED_MESSAGE", "TF_RING_FULL", "TF_INVALID_NAME", "reserved_13", "reserved_14", "reserved_15"};

PyObject *header_dict(const uint8_t *b) {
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

/* HEADER_OFFSETS: each header field's byte offset (segment.h), by the name header_dict gives it,
 * for Python code that reads a header before (or without) a Reader: the magic, the pid. */
static PyObject *header_offsets(void) {
    static const struct {
        const char *name;
        int offset;
    } f[] = {{"magic", H_MAGIC},
             {"format_version", H_VERSION},
             {"header_size", H_HEADER_SIZE},
             {"segment_size", H_SEGMENT_SIZE},
             {"max_frames", H_MAX_FRAMES},
             {"ring_capacity", H_RING_CAPACITY},
             {"name_capacity", H_NAME_CAPACITY},
             {"frame_stride", H_FRAME_STRIDE},
             {"frames_offset", H_FRAMES_OFFSET},
             {"cache_time_ns", H_CACHE_TIME},
             {"incarnation", H_INCARNATION},
             {"writer_pid", H_WRITER_PID},
             {"state", H_STATE},
             {"created_realtime_ns", H_CREATED_NS},
             {"heartbeat_mono_ns", H_HEARTBEAT_NS},
             {"writer_time_ns", H_WRITER_TIME_NS},
             {"clock_kind", H_CLOCK_KIND},
             {"frame_count", H_FRAME_COUNT},
             {"stored", H_STORED},
             {"overwritten", H_OVERWRITTEN},
             {"clears", H_CLEARS},
             {"messages", H_MESSAGES},
             {"rejected", H_REJECTED},
             {"notify", H_NOTIFY},
             {"authority_changes", H_AUTHORITY_CHANGES}};
    PyObject *d = PyDict_New();
    for (size_t i = 0; d && i < sizeof f / sizeof f[0]; i++) {
        PyObject *v = PyLong_FromLong(f[i].offset);
        if (!v || PyDict_SetItemString(d, f[i].name, v) < 0) Py_CLEAR(d);
        Py_XDECREF(v);
    }
    return d;
}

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

/* set_contended_budget(ns) -> the previous: how long this thread's lookups wait out a frame
 * left mid-write (py_core.h), e.g. a caller's timeout; SHMTF_CONTENDED_NS by default. */
static PyObject *mod_set_contended_budget(PyObject *self, PyObject *arg) {
    (void)self;
    int64_t ns;
    if (parse_stamp(arg, &ns, "budget_ns") < 0) return NULL;
    int64_t prev = contended_budget_ns;
    contended_budget_ns = ns > 0 ? ns : 0;
    return PyLong_FromLongLong(prev);
}

/* rotation_read_back(x, y, z, w) -> (x, y, z, w): the rotation tf2 stores and prints (store.h). */
static PyObject *mod_rotation_read_back(PyObject *self, PyObject *args) {
    (void)self;
    double q[4], out[4];
    if (!PyArg_ParseTuple(args, "dddd", &q[0], &q[1], &q[2], &q[3])) return NULL;
    store_rotation_read_back(q, out);
    return Py_BuildValue("(dddd)", out[0], out[1], out[2], out[3]);
}

/* writer_liveness(state, heartbeat_age_ns) -> index into WRITER_LIVENESS_NAMES (liveness.h). */
static PyObject *mod_writer_liveness(PyObject *self, PyObject *args) {
    (void)self;
    unsigned int state;
    long long age;
    if (!PyArg_ParseTuple(args, "IL", &state, &age)) return NULL;
    return PyLong_FromLong(writer_liveness(state, age));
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

/* The module's functions: the one table of them (each file's type has its own). */
static PyMethodDef module_methods[] = {
    {"set_state", mod_set_state, METH_VARARGS, "set_state(buffer, state)"},
    {"set_contended_budget", mod_set_contended_budget, METH_O,
     "set_contended_budget(ns) -> previous: how long this thread's lookups wait out a frame left mid-write"},
    {"rotation_read_back", mod_rotation_read_back, METH_VARARGS,
     "rotation_read_back(x, y, z, w) -> (x, y, z, w): the rotation tf2 stores and prints"},
    {"writer_liveness", mod_writer_liveness, METH_VARARGS,
     "writer_liveness(state, heartbeat_age_ns) -> int: the writer's liveness, an index into WRITER_LIVENESS_NAMES"},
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
    if (bufferbase_intern_names() < 0) return NULL;
    PyObject *m = PyModule_Create(&moduledef);
    if (!m) return NULL;
    PyModule_AddObjectRef(m, "Transform", (PyObject *)&TransformType);
    PyModule_AddObjectRef(m, "Reader", (PyObject *)&ReaderType);
    PyModule_AddObjectRef(m, "Writer", (PyObject *)&WriterType);
    PyObject *api = writer_api_capsule();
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
    PyModule_AddObject(m, "MAGIC", PyBytes_FromStringAndSize(SHMTF_MAGIC, SHMTF_MAGIC_LEN));
    PyObject *offsets = header_offsets();
    if (!offsets || PyModule_AddObject(m, "HEADER_OFFSETS", offsets) < 0) {
        Py_XDECREF(offsets);
        Py_DECREF(m);
        return NULL;
    }
    PyModule_AddIntConstant(m, "HEADER_SIZE", SHMTF_HEADER_SIZE);
    PyModule_AddIntConstant(m, "SAMPLE_SIZE", SHMTF_SAMPLE_SIZE);
    PyModule_AddIntConstant(m, "AUTHORITY_CAPACITY", SHMTF_AUTHORITY_CAPACITY);
    PyModule_AddIntConstant(m, "MAX_FRAMES_LIMIT", SHMTF_MAX_FRAMES_LIMIT);
    PyModule_AddIntConstant(m, "RING_CAPACITY_LIMIT", SHMTF_MAX_RING_LIMIT);
    PyModule_AddIntConstant(m, "NAME_CAPACITY_LIMIT", SHMTF_MAX_NAME_LIMIT);
    PyModule_AddIntConstant(m, "SEGMENT_NAME_MAX", SHMTF_SEGMENT_NAME_MAX);
    PyModule_AddObject(m, "STAMP_MIN", PyLong_FromLongLong(SHMTF_STAMP_MIN));
    PyModule_AddObject(m, "STAMP_MAX", PyLong_FromLongLong(SHMTF_STAMP_MAX));
    PyModule_AddObject(m, "CACHE_TIME_MAX", PyLong_FromLongLong(SHMTF_CACHE_TIME_MAX));
    PyModule_AddObject(m, "CONTENDED_NS", PyLong_FromLongLong(SHMTF_CONTENDED_NS));
    PyModule_AddIntConstant(m, "STATE_INITIALIZING", STATE_INITIALIZING);
    PyModule_AddIntConstant(m, "STATE_OPEN", STATE_OPEN);
    PyModule_AddIntConstant(m, "STATE_CLOSED", STATE_CLOSED);
    PyModule_AddIntConstant(m, "STATE_SUPERSEDED", STATE_SUPERSEDED);
    PyModule_AddIntConstant(m, "CLOCK_SYSTEM", CLOCK_KIND_SYSTEM);
    PyModule_AddObject(m, "WRITER_STALE_NS", PyLong_FromLongLong(SHMTF_WRITER_STALE_NS));
    PyObject *liveness = PyTuple_New(SHMTF_WRITER_STARTING + 1);
    for (int i = 0; liveness && i <= SHMTF_WRITER_STARTING; i++)
        PyTuple_SET_ITEM(liveness, i, PyUnicode_FromString(WRITER_LIVENESS_NAMES[i]));
    if (liveness) PyModule_AddObject(m, "WRITER_LIVENESS_NAMES", liveness);
    PyModule_AddIntConstant(m, "CLOCK_SIM", CLOCK_KIND_SIM);
    PyObject *reasons = PyTuple_New(SHMTF_N_REASONS);
    for (int i = 0; reasons && i < SHMTF_N_REASONS; i++)
        PyTuple_SET_ITEM(reasons, i, PyUnicode_FromString(REASON_NAMES[i]));
    if (reasons) PyModule_AddObject(m, "REASONS", reasons);
    return m;
}
