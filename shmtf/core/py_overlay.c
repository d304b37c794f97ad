/*
 * shmtf._core.Reader's overlay: a Buffer's local frames answered together with the shared
 * segment's (set_shared). The logic (id tables, frame order, the text) is the core's
 * (overlay.h); this file links two Readers through it and keeps it current.
 *
 * The reader of a Buffer's private segment is linked to the reader of the shared segment with
 * set_shared(); its lookups then walk both. The tables are rebuilt (under the GIL, as every
 * overlay lookup runs) when either segment's frame count or the local data set changes
 * (touch()), or the shared reader is replaced (a writer restart: the Buffer links the new one).
 * note_frames() records, for the frame order, when the local store allocated its frames.
 */
#include "py_core.h"

#include <stdlib.h>

#include "query.h"

typedef struct overlay {
    ReaderObject *base; /* the shared segment's reader (strong reference) */
    seg_t base_seg;
    walk_ctx_t lctx;    /* the persistent context's overlay half: this reader's segment */
    ov_t core;          /* over base_seg / base->cnames and this reader's seg / cnames */
} overlay_t;

/* Names for the core's messages through a Buffer's overlay (frames of both segments). */
const char *overlay_namer_name(void *ctx, uint32_t id, size_t *len) {
    const char *s = overlay_name(ctx, id);
    if (len) *len = strlen(s);
    return s;
}

int overlay_namer_all(void *ctx, strbuf_t *out) {
    ReaderObject *r = ctx;
    return ov_all_frames_as_string(&r->ov->core, &r->born, out);
}

/* A walk context for one lookup on `r`: over its segment, or over both when linked. */
void reader_walk_init(ReaderObject *r, walk_ctx_t *ctx, walk_ctx_t *lctx) {
    if (!r->ov) {
        walk_ctx_init(ctx, &r->seg);
        ctx->contended_ns = GIL_CONTENDED_NS; /* its callers hold the GIL */
        return;
    }
    walk_ctx_init(ctx, &r->ov->base_seg);
    walk_ctx_init(lctx, &r->seg);
    ctx->contended_ns = lctx->contended_ns = GIL_CONTENDED_NS;
    ov_bind(&r->ov->core, ctx, lctx);
}

void overlay_free(ReaderObject *r) {
    overlay_t *ov = r->ov;
    if (!ov) return;
    r->ov = NULL;
    Py_XDECREF(ov->base);
    ov_free(&ov->core);
    free(ov);
    walk_ctx_init(&r->ctx, &r->seg);
    r->ctx.contended_ns = GIL_CONTENDED_NS;
}

static void name_cache_clear(ReaderObject *r) {
    for (int i = 0; i < NAME_CACHE; i++) Py_CLEAR(r->nc_name[i]);
}

/* 1: the linked shared reader is usable; 0: it was released or superseded (re-link). */
static int overlay_base_ok(ReaderObject *r) {
    ReaderObject *base = r->ov->base;
    return base->has_view && ld32(base->seg.base + H_STATE) != STATE_SUPERSEDED;
}

/* Record `shared_count` as the birth of every local frame allocated since the last call. */
static int born_note(ReaderObject *r, uint32_t shared_count) {
    if (ov_born_note(&r->born, &r->seg, shared_count) == SHMTF_OK) return 0;
    PyErr_NoMemory();
    return -1;
}

/* note_frames(): the local store may have allocated frames; they come after today's shared ones. */
PyObject *reader_note_frames(ReaderObject *r, PyObject *unused) {
    (void)unused;
    uint32_t shared = r->ov && overlay_base_ok(r) ? ov_shared_count(&r->ov->core) : 0;
    if (reader_live(r) < 0 || born_note(r, shared) < 0) return NULL;
    Py_RETURN_NONE;
}

static long dict_id(PyObject *names, PyObject *name) {
    PyObject *v = PyDict_GetItemWithError(names, name);
    if (!v) return PyErr_Occurred() ? -1 : 0;
    return PyLong_AsLong(v);
}

static int overlay_rebuild(ReaderObject *r) {
    overlay_t *ov = r->ov;
    if (reader_refresh(ov->base) < 0 || reader_refresh(r) < 0) return -1;
    /* frames allocated without note_frames: from now on */
    if (born_note(r, (uint32_t)PyList_GET_SIZE(ov->base->ids)) < 0) return -1;
    uint32_t bad = 0;
    int gd = ov_rebuild(&ov->core, &bad);
    if (gd != GD_OK) {
        walk_err_t e = {.code = gd == GD_CORRUPT ? WALK_CORRUPT : WALK_CONTENDED, .frame = bad};
        raise_walk(r, &e, 0, 0);
        return -1;
    }
    ov_bind(&ov->core, &r->ctx, &ov->lctx);
    walk_ctx_refresh(&r->ctx);
    name_cache_clear(r); /* a name may mean another frame now */
    return 0;
}

/* Make the tables current; -1 with an exception (SegmentSupersededError: link the new reader). */
int overlay_sync(ReaderObject *r) {
    if (!overlay_base_ok(r)) {
        PyErr_SetString(E_Superseded, "the shared segment these local transforms were linked to was replaced "
                                      "by a newer writer");
        return -1;
    }
    return ov_stale(&r->ov->core) ? overlay_rebuild(r) : 0;
}

/* For BufferBase's fast path: 1 ready, 0 leave the call to Python (re-link), -1 error. */
int overlay_ready(ReaderObject *r) {
    if (!overlay_base_ok(r)) return 0;
    return overlay_sync(r) < 0 ? -1 : 1;
}

/* The canonical id of a name (the reader's dicts map a str to each segment's raw id fast). */
long overlay_find(ReaderObject *r, PyObject *name) {
    if (overlay_sync(r) < 0) return -1;
    overlay_t *ov = r->ov;
    long L = dict_id(r->names, name);
    if (L < 0) return -1;
    if (L > 0) return ov_canon_local(&ov->core, (uint32_t)L);
    long S = dict_id(ov->base->names, name);
    return S <= 0 ? S : ov_canon_shared(&ov->core, (uint32_t)S);
}

const char *overlay_name(ReaderObject *r, uint32_t id) {
    uint32_t L = id > SHMTF_LOCAL_BASE ? id - SHMTF_LOCAL_BASE : 0;
    if ((L ? L > r->cnames.count : id > r->ov->base->cnames.count) &&
        reader_refresh(L ? r : r->ov->base) < 0)
        PyErr_Clear();
    return ov_name(&r->ov->core, id, NULL);
}

const char *own_name(ReaderObject *r, uint32_t id) {
    return r->ov && id ? overlay_name(r, SHMTF_LOCAL_BASE + id) : reader_name(r, id);
}

/* tf2 allFramesAsString over both segments, in the Buffer's order (overlay.h). */
PyObject *overlay_all_frames(ReaderObject *r) {
    if (overlay_sync(r) < 0) return NULL;
    strbuf_t b;
    sb_init(&b);
    int rc = ov_all_frames_as_string(&r->ov->core, &r->born, &b);
    if (rc != SHMTF_OK) {
        raise_text(rc, &b);
        return NULL;
    }
    PyObject *res = sb_unicode(&b);
    sb_free(&b);
    return res;
}

/* ordered_frame_names(): every frame name the lookups know, in the Buffer's order (tf2's id
 * order; for a plain reader its id order). */
PyObject *reader_ordered_frame_names(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_live(r) < 0 || reader_refresh(r) < 0) return NULL;
    if (!r->ov) return PyList_GetSlice(r->ids, 0, PyList_GET_SIZE(r->ids));
    if (overlay_sync(r) < 0) return NULL;
    uint32_t n;
    uint32_t *o = ov_order(&r->ov->core, &r->born, &n);
    if (!o) return PyErr_NoMemory();
    PyObject *out = PyList_New(n);
    for (uint32_t i = 0; out && i < n; i++) {
        uint32_t id = o[i];
        PyObject *ids = id > SHMTF_LOCAL_BASE ? r->ids : r->ov->base->ids;
        PyList_SET_ITEM(out, i, Py_NewRef(PyList_GET_ITEM(ids, (id > SHMTF_LOCAL_BASE ? id - SHMTF_LOCAL_BASE : id) - 1)));
    }
    free(o);
    return out;
}

/* set_shared(reader or None): answer this reader's lookups together with that segment. */
PyObject *reader_set_shared(ReaderObject *r, PyObject *arg) {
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
    if (!ov) return PyErr_NoMemory();
    ov->base_seg = base->seg;
    if (ov_init(&ov->core, &ov->base_seg, &base->cnames, &r->seg, &r->cnames) != SHMTF_OK) {
        free(ov);
        return PyErr_NoMemory();
    }
    if (born_note(r, 0) < 0) {
        ov_free(&ov->core);
        free(ov);
        return NULL;
    }
    /* a new shared segment: the local frames known so far were learned before all of its frames */
    for (uint32_t L = 1; L <= r->born.n; L++) r->born.at[L] = 0;
    overlay_free(r);
    Py_INCREF(base);
    ov->base = base;
    r->ov = ov;
    walk_ctx_init(&r->ctx, &ov->base_seg);
    r->ctx.contended_ns = GIL_CONTENDED_NS;
    walk_ctx_init(&ov->lctx, &r->seg);
    ov_bind(&ov->core, &r->ctx, &ov->lctx);
    if (overlay_sync(r) < 0) {
        overlay_free(r);
        return NULL;
    }
    Py_RETURN_NONE;
}

/* touch(): the local data set changed (a frame got its first sample, or clear()). */
PyObject *reader_touch(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (r->ov) r->ov->core.gen++;
    name_cache_clear(r);
    Py_RETURN_NONE;
}

PyObject *reader_shared(ReaderObject *r, void *c) {
    (void)c;
    return Py_NewRef(r->ov ? (PyObject *)r->ov->base : Py_None);
}
