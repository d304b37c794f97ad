/*
 * shmtf._core.Reader's overlay: a Buffer's local frames answered together with the shared
 * segment's (set_shared), and the frame order of both.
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
#include "py_core.h"

#include <stdlib.h>

#include "query.h"

/* Names for the core's messages through a Buffer's overlay (frames of both segments). */
const char *overlay_namer_name(void *ctx, uint32_t id, size_t *len) {
    const char *s = overlay_name(ctx, id);
    if (len) *len = strlen(s);
    return s;
}

int overlay_namer_all(void *ctx, strbuf_t *out) {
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
void reader_walk_init(ReaderObject *r, walk_ctx_t *ctx, walk_ctx_t *lctx) {
    if (!r->ov) {
        walk_ctx_init(ctx, &r->seg);
        ctx->contended_ns = GIL_CONTENDED_NS; /* its callers hold the GIL */
        return;
    }
    walk_ctx_init(ctx, &r->ov->base_seg);
    walk_ctx_init(lctx, &r->seg);
    ctx->contended_ns = lctx->contended_ns = GIL_CONTENDED_NS;
    overlay_bind(r->ov, ctx, lctx);
}

void overlay_free(ReaderObject *r) {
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
    r->ctx.contended_ns = GIL_CONTENDED_NS;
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
PyObject *reader_note_frames(ReaderObject *r, PyObject *unused) {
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
int overlay_sync(ReaderObject *r) {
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
int overlay_ready(ReaderObject *r) {
    if (!overlay_base_ok(r)) return 0;
    return overlay_sync(r) < 0 ? -1 : 1;
}

long overlay_find(ReaderObject *r, PyObject *name) {
    if (overlay_sync(r) < 0) return -1;
    overlay_t *ov = r->ov;
    long L = dict_id(r->names, name);
    if (L < 0) return -1;
    if (L > 0) return (uint32_t)L <= ov->seen_own_fc ? ov->l2c[L] : SHMTF_LOCAL_BASE + (uint32_t)L;
    long S = dict_id(ov->base->names, name);
    if (S <= 0) return S;
    return (uint32_t)S <= ov->seen_base_fc ? ov->s2c[S] : (uint32_t)S;
}

const char *overlay_name(ReaderObject *r, uint32_t id) {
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

const char *own_name(ReaderObject *r, uint32_t id) {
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

/* The place of a frame in the Buffer's order (this file's comment): shared frame S at 2S, local frame L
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
PyObject *overlay_all_frames(ReaderObject *r) {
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
PyObject *reader_ordered_frame_names(ReaderObject *r, PyObject *unused) {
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
    r->ctx.contended_ns = GIL_CONTENDED_NS;
    walk_ctx_init(&ov->lctx, &r->seg);
    overlay_bind(ov, &r->ctx, &ov->lctx);
    if (overlay_sync(r) < 0) {
        overlay_free(r);
        return NULL;
    }
    Py_RETURN_NONE;
}

/* touch(): the local data set changed (a frame got its first sample, or clear()). */
PyObject *reader_touch(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (r->ov) r->ov->gen++;
    name_cache_clear(r);
    Py_RETURN_NONE;
}

PyObject *reader_shared(ReaderObject *r, void *c) {
    (void)c;
    return Py_NewRef(r->ov ? (PyObject *)r->ov->base : Py_None);
}
