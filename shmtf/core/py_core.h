/*
 * What the files of shmtf._core (the Python face of the C core) share: the object layouts of
 * Transform and Reader, the exception classes, and the functions one file's type uses from
 * another's. Nothing here is public: shmtf.h is the C API.
 *
 *   module.c              the module: its functions, method table, init; the exceptions; the header as a dict
 *   py_args.c             Python values in (stamps, lookup times) and core statuses out (exceptions)
 *   py_transform.c        Transform, a looked-up transform (numpy views on demand)
 *   py_reader.c           Reader: its state (mapping, names), init and release, the method table
 *   py_reader_lookup.c    Reader's lookups: lookup, lookup_full, can_transform, the batches
 *   py_reader_inspect.c   Reader's inspection: frames, samples, header, texts, the notify word
 *   py_overlay.c          Reader's overlay: a Buffer's local frames answered with the shared segment
 *   py_buffercore.c       Reader's tf2_py extras: latest common time, velocity
 *   py_bufferbase.c       BufferBase (shmtf.Buffer's fast path) and the TransformStamped builder
 *   py_writer.c           Writer, the single writer's inserts, and the API lent to shmtf._rclloop
 */
#ifndef SHMTF_PY_CORE_H
#define SHMTF_PY_CORE_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdatomic.h>
#include <stdint.h>

#include "batch.h"
#include "lookup.h"
#include "names.h"
#include "overlay.h"
#include "text.h"
#include "tfmath.h"

/* numpy's C API table: module.c imports it (import_array), py_transform.c uses it */
#define SHMTF_NUMPY_API shmtf_core_numpy_api

/* Everything declared here is internal to the extension: hidden, so that calls between its files
 * are direct and a function stays inlinable in its own file (a default-visibility function of a
 * shared object may be interposed, which rules both out). Only PyInit__core is exported. */
#pragma GCC visibility push(hidden)

/* ---------------------------------------------------------------- exceptions (module.c) */

/* The classes of shmtf.errors, fetched at import, so that C and Python raise the same types. */
extern PyObject *E_Lookup, *E_Connectivity, *E_Extrapolation, *E_InvalidArgument, *E_Corrupt, *E_Contended,
    *E_Superseded, *E_Version, *E_Malformed;

/* The header fields as a dict (Reader.header, Writer.header). */
PyObject *header_dict(const uint8_t *b);

/* ---------------------------------------------------------------- py_args.c */

int parse_stamp(PyObject *o, int64_t *out, const char *what);
int parse_store_stamp(PyObject *o, int64_t *out, const char *what);
int raise_time_range(const char *what, int64_t t);
int parse_lookup_time(PyObject *o, int64_t *out, const char *what, PyObject **msg);
PyObject *status_class(int status);
PyObject *sb_unicode(strbuf_t *b);
void raise_text(int status, strbuf_t *b);

/* ---------------------------------------------------------------- Transform (py_transform.c) */

typedef struct {
    PyObject_HEAD
    double t[3];
    double q[4];
    int64_t stamp;
    PyObject *frame_id;
    PyObject *child_frame_id;
    PyObject *t_arr, *q_arr;
} TransformObject;

extern PyTypeObject TransformType;

/* A new Transform (inline: every lookup ends here). */
static inline PyObject *transform_new_from(const xform_t *x, int64_t stamp, PyObject *frame_id, PyObject *child) {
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

/* ---------------------------------------------------------------- Reader (py_reader*.c) */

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
     * answered together with (py_overlay.c); NULL for a plain reader. */
    struct overlay *ov;
    /* For a Buffer's private store: when each local frame was allocated (note_frames), which
     * orders local frames among the shared ones (overlay.h). */
    ov_born_t born;
    /* BufferBase's fast path looks at the writer's heartbeat once every GONE_CHECK_EVERY calls
     * (py_bufferbase.c); the calls since it last did (under the GIL). */
    uint32_t gone_check;
} ReaderObject;

extern PyTypeObject ReaderType;

/* py_reader.c: the reader's state */
int reader_refresh(ReaderObject *r);
long reader_find(ReaderObject *r, PyObject *name);
const char *reader_name(ReaderObject *r, uint32_t id);
int reader_live(ReaderObject *r);
PyObject *walk_message(ReaderObject *r, const walk_err_t *e, uint32_t target, uint32_t source, PyObject **cls);
void raise_walk(ReaderObject *r, const walk_err_t *e, uint32_t target, uint32_t source);

/* py_overlay.c: name and id resolution across the local and the shared segment */
long overlay_find(ReaderObject *r, PyObject *name);
const char *overlay_name(ReaderObject *r, uint32_t id);
/* The name of a raw id read from this reader's own segment (inspection: frames, samples). */
const char *own_name(ReaderObject *r, uint32_t id);
int overlay_sync(ReaderObject *r);
/* For BufferBase's fast path: 1 ready, 0 leave the call to Python (re-link), -1 error. */
int overlay_ready(ReaderObject *r);
PyObject *overlay_all_frames(ReaderObject *r);
void overlay_free(ReaderObject *r);
/* A walk context for one lookup on `r`: over its segment, or over both when linked. */
void reader_walk_init(ReaderObject *r, walk_ctx_t *ctx, walk_ctx_t *lctx);
/* The core's message namer over both segments (text.h), for walk_message. */
const char *overlay_namer_name(void *ctx, uint32_t id, size_t *len);
int overlay_namer_all(void *ctx, strbuf_t *out);

/* The checks before every lookup (inline: every lookup starts here). */
static inline int reader_check_state(ReaderObject *r) {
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

/*
 * A frame left mid-write (its seq stays odd: a writer preempted inside an insert, or one that
 * died there). A walk waits such a frame out for GIL_CONTENDED_NS only, holding the GIL; the
 * Reader's methods then sleep without the GIL and try again (contended_again) until this
 * thread's budget is spent: SHMTF_CONTENDED_NS, or what set_contended_budget gave (a caller's
 * timeout). canTransform answers (False, why) then; the others raise SegmentContendedError.
 */
#define GIL_CONTENDED_NS 1000000LL
extern _Thread_local int64_t contended_budget_ns;
/* After a failed call (NULL returned): 1 when it failed on a busy frame and the budget allows
 * another try (the error cleared, slept without the GIL, the reader checked again); else 0 with
 * an error set. *since: 0 before the first retry of a call. */
int contended_again(ReaderObject *r, int64_t *since);
/* The wait itself, no error involved: 1 slept (try again), 0 budget spent, -1 the reader is
 * unusable now (error set). */
int contended_wait(ReaderObject *r, int64_t *since);
/* canTransform's answer for a call that failed on a busy frame: (False, the error's text);
 * NULL (the error left set) for any other error. */
PyObject *contended_false(void);

/* py_reader_lookup.c: what the tf2_py extras and BufferBase use */
uint32_t validate_frame(ReaderObject *r, PyObject *name, const char *arg);
/* tf2 lookupTransformImpl(target, source, time) by name: identity for equal names, else the walk. */
int lookup_leg(ReaderObject *r, walk_ctx_t *ctx, PyObject *target, PyObject *source, int64_t time, xform_t *out);
PyObject *lookup_at(ReaderObject *r, PyObject *target, PyObject *source, int64_t time);

/* Reader's methods, in py_reader.c's table, defined by the file of their kind */
PyObject *reader_lookup(ReaderObject *r, PyObject *const *args, Py_ssize_t nargs);
PyObject *reader_lookup_full(ReaderObject *r, PyObject *args);
PyObject *reader_can_transform(ReaderObject *r, PyObject *args);
PyObject *reader_can_transform_full(ReaderObject *r, PyObject *args);
PyObject *reader_lookup_many(ReaderObject *r, PyObject *args);
PyObject *reader_transform_points(ReaderObject *r, PyObject *args);
PyObject *reader_all_frames_as_string(ReaderObject *r, PyObject *unused);
PyObject *reader_all_frames_as_yaml(ReaderObject *r, PyObject *unused);
PyObject *reader_frames(ReaderObject *r, PyObject *unused);
PyObject *reader_samples(ReaderObject *r, PyObject *name);
PyObject *reader_header(ReaderObject *r, PyObject *unused);
PyObject *reader_names(ReaderObject *r, PyObject *unused);
PyObject *reader_state(ReaderObject *r, PyObject *unused);
PyObject *reader_clock(ReaderObject *r, PyObject *unused);
PyObject *reader_notify_word(ReaderObject *r, PyObject *unused);
PyObject *reader_wait_notify(ReaderObject *r, PyObject *args);
PyObject *reader_incarnation(ReaderObject *r, void *c);
PyObject *reader_set_shared(ReaderObject *r, PyObject *arg);
PyObject *reader_touch(ReaderObject *r, PyObject *unused);
PyObject *reader_note_frames(ReaderObject *r, PyObject *unused);
PyObject *reader_ordered_frame_names(ReaderObject *r, PyObject *unused);
PyObject *reader_shared(ReaderObject *r, void *c);
PyObject *reader_latest_common_time(ReaderObject *r, PyObject *args);
PyObject *reader_velocity(ReaderObject *r, PyObject *args);

/* ---------------------------------------------------------------- BufferBase (py_bufferbase.c) */

extern PyTypeObject BufferBaseType;
/* The attribute names BufferBase and the message builder use, interned (at import). */
int bufferbase_intern_names(void);
PyObject *mod_set_message_classes(PyObject *self, PyObject *args);
PyObject *transform_to_message(PyObject *self, PyObject *t);

/* ---------------------------------------------------------------- Writer (py_writer.c) */

extern PyTypeObject WriterType;
/* The API lent to shmtf._rclloop (writer_api.h), as a capsule. */
PyObject *writer_api_capsule(void);

#pragma GCC visibility pop

#endif
