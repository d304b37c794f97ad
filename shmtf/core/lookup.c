/*
 * Lookups: reading frames under their seqlock, tf2's getLatestCommonTime and
 * walkToTopParent, and tf2's quaternion and matrix arithmetic.
 *
 * The algorithm follows tf2 (ROS 2 Jazzy) step for step so that results,
 * error kinds and the stamps quoted in error messages are the same; the
 * arithmetic is done in the same order so that results agree to rounding.
 */
#define _POSIX_C_SOURCE 200809L /* clock_gettime, nanosleep */
#include <math.h>
#include <time.h>

#include "lookup.h"
#include "tfmath.h"
#include "timerange.h"

/*
 * Waiting for a frame the writer is changing. The writer holds a frame's seq odd for one
 * insert (well under a microsecond), but it can be preempted inside it on a loaded host.
 * So: spin briefly, then sleep-poll, and give up only after SHMTF_CONTENDED_NS of wall time,
 * which only a writer that died mid-write causes.
 */
static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* Returns 0 to try again, -1 when the frame has been busy for too long. */
int seg_backoff(backoff_t *b) {
    if (b->spins < SHMTF_SPINS) {
        b->spins++;
        cpu_relax();
        return 0;
    }
    int64_t t = now_ns();
    if (b->deadline == 0) b->deadline = t + (b->limit_ns > 0 ? b->limit_ns : SHMTF_CONTENDED_NS);
    if (t > b->deadline) return -1;
    struct timespec pause = {0, 20000};
    nanosleep(&pause, NULL);
    return 0;
}

/* ---------------------------------------------------------------- math */

void xform_identity(xform_t *x) {
    static const double t0[3] = {0, 0, 0}, q0[4] = {0, 0, 0, 1};
    xform_from_tq(x, t0, q0);
}

void xform_from_tq(xform_t *x, const double t[3], const double q[4]) {
    memcpy(x->t, t, sizeof x->t);
    matrix_from_quat(q, x->m);
    quat_from_matrix(x->m, x->q);
}

void xform_compose(const xform_t *a, const xform_t *b, xform_t *out) {
    xform_t r;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            r.m[i * 3 + j] = a->m[i * 3 + 0] * b->m[0 * 3 + j] + a->m[i * 3 + 1] * b->m[1 * 3 + j] +
                             a->m[i * 3 + 2] * b->m[2 * 3 + j];
        }
    }
    xform_apply(a, b->t, r.t);
    quat_from_matrix(r.m, r.q);
    *out = r;
}

void xform_apply(const xform_t *x, const double p[3], double out[3]) {
    double r[3];
    for (int i = 0; i < 3; i++)
        r[i] = x->m[i * 3 + 0] * p[0] + x->m[i * 3 + 1] * p[1] + x->m[i * 3 + 2] * p[2] + x->t[i];
    memcpy(out, r, sizeof r);
}

static void slerp_prepare(cursor_t *c) {
    slerp_constants(c->lo.q, c->hi.q, &c->theta, &c->sign, &c->inv_sin, &c->slerp_same);
}

/* tf2 TimeCache::interpolate between the cursor's bracket (lo older, hi newer).
 * No overflow: frame_get takes a bracket only with both stamps in timerange.h's range and
 * lo <= time < hi, so both differences lie in [0, 2^62). */
static inline void interpolate(const cursor_t *c, int64_t time, sample_t *out) {
    const sample_t *one = &c->lo, *two = &c->hi;
    double ratio = (double)(time - one->stamp) / (double)(two->stamp - one->stamp);
    double s = 1.0 - ratio;
    for (int i = 0; i < 3; i++) out->t[i] = lerp1(s, ratio, one->t[i], two->t[i]);
    if (c->slerp_same) {
        memcpy(out->q, one->q, sizeof out->q);
    } else {
        double s0 = sin_slerp((1.0 - ratio) * c->theta);
        double s1 = sin_slerp(ratio * c->theta);
        for (int i = 0; i < 4; i++) out->q[i] = slerp1(one->q[i], two->q[i], s0, s1, c->sign, c->inv_sin);
    }
    out->stamp = one->stamp;
    out->parent = one->parent;
}

/* A bracket whose stamps no writer stores (a damaged segment): interpolating in it could overflow. */
static int bracket_in_range(const cursor_t *c) {
    return stamp_in_range(c->lo.stamp) && stamp_in_range(c->hi.stamp);
}

/* ---------------------------------------------------------------- frame reads */

/* A frame count past the capacity is corruption: never trust ids beyond max_frames. */
static uint32_t frame_count_clamped(const seg_t *seg) {
    uint32_t fc = ld32_acq(seg->base + H_FRAME_COUNT);
    return fc > seg->max_frames ? seg->max_frames : fc;
}

void walk_ctx_init(walk_ctx_t *ctx, const seg_t *seg) {
    ctx->seg = seg;
    ctx->frame_count = frame_count_clamped(seg);
    ctx->ov = NULL;
    ctx->s2c = ctx->l2c = ctx->l2s = NULL;
    ctx->s2c_n = ctx->l2c_n = 0;
    ctx->contended_ns = 0;
    for (int i = 0; i < SHMTF_NCURSORS; i++) {
        ctx->cur[i].id = 0; /* no frame has id 0 */
        ctx->cur[i].valid = 0;
        ctx->cur[i].latest_valid = 0;
        ctx->cur[i].memo_valid = 0;
    }
}

void walk_ctx_refresh(walk_ctx_t *ctx) {
    ctx->frame_count = frame_count_clamped(ctx->seg);
    if (ctx->ov) ctx->ov->frame_count = frame_count_clamped(ctx->ov->seg);
}

/* Direct-mapped by id: a chain's frames usually have distinct low bits; a clash only costs a re-read. */
static inline cursor_t *cursor_for(walk_ctx_t *ctx, uint32_t id) {
    cursor_t *c = &ctx->cur[id & (SHMTF_NCURSORS - 1)];
    if (c->id != id) {
        c->id = id;
        c->valid = 0;
        c->latest_valid = 0;
        c->memo_valid = 0;
    }
    return c;
}

/* A parent id is valid if it names a published frame; the count may have grown since the snapshot. */
int walk_parent_ok(walk_ctx_t *ctx, uint32_t parent) {
    if (parent <= ctx->frame_count) return 1;
    uint32_t fc = ld32_acq(ctx->seg->base + H_FRAME_COUNT);
    if (fc > ctx->seg->max_frames) return 0;
    ctx->frame_count = fc;
    return parent <= fc;
}

static inline int64_t stamp_at(const seg_t *s, uint8_t *fr, uint32_t start, uint32_t i) {
    return (int64_t)ld64(seg_slot(s, fr, ring_pos(s, start, i)) + S_STAMP);
}
static inline void sample_at(const seg_t *s, uint8_t *fr, uint32_t start, uint32_t i, sample_t *out) {
    sample_load(seg_slot(s, fr, ring_pos(s, start, i)), out);
}

/* frame_get's read of the frame: the answer into `out`. */
static int frame_get_read(walk_ctx_t *ctx, int64_t time, sample_t *out, int64_t *t1, cursor_t *c, uint8_t *fr);

/*
 * tf2 TimeCache::getData (and StaticCache::getData) for frame `id` at `time`. On GD_OK *res
 * points at the (interpolated) sample's translation, rotation and parent, what the walk reads
 * (its stamp is not the answer's): the cursor's own copy while the frame is unchanged, else
 * `buf` (nothing is copied out of a cursor). On an extrapolation status, t1 receives the
 * buffer stamp quoted by tf2. The cursor hits are inlined into the walk; reads are not.
 * memo: keep (and reuse) an interpolated sample for this very time (the latest path).
 */
static inline int frame_get(walk_ctx_t *ctx, uint32_t id, int64_t time, sample_t *buf, const sample_t **res,
                            int64_t *t1, int memo) {
    uint8_t *fr = seg_frame(ctx->seg, id - 1);
    cursor_t *c = cursor_for(ctx, id);
    if (c->valid && ld64_acq(fr + F_SEQ) == c->seq) {
        if (c->kind == KIND_NONE) return GD_NO_CACHE;
        if (c->kind == KIND_STATIC) {
            *res = &c->lo;
            return GD_OK;
        }
        if (c->has_hi && time >= c->lo.stamp && time < c->hi.stamp && !(c->lo_is_oldest && time == c->lo.stamp)) {
            if (c->lo.parent != c->hi.parent) {
                *res = &c->lo;
            } else if (!memo) {
                interpolate(c, time, buf);
                *res = buf;
            } else {
                if (!(c->memo_valid && c->memo_time == time && c->memo_seq == c->seq)) {
                    interpolate(c, time, &c->memo);
                    c->memo_time = time;
                    c->memo_seq = c->seq;
                    c->memo_valid = 1;
                }
                *res = &c->memo; /* what interpolate gives for this bracket and time */
            }
            return GD_OK;
        }
        if (!c->has_hi && c->lo_is_newest && time == c->lo.stamp) {
            *res = &c->lo;
            return GD_OK;
        }
    }
    *res = buf;
    return frame_get_read(ctx, time, buf, t1, c, fr);
}

/* frame_get's read of the frame under its seqlock, refilling the cursor. */
__attribute__((noinline)) static int frame_get_read(walk_ctx_t *ctx, int64_t time, sample_t *out, int64_t *t1,
                                                    cursor_t *c, uint8_t *fr) {
    const seg_t *s = ctx->seg;
    c->valid = 0;
    for (backoff_t b = {0, 0, ctx->contended_ns};; ) {
        uint64_t seq = seq_read_begin(fr);
        if (seq & 1) {
            if (seg_backoff(&b) < 0) break;
            continue;
        }
        uint32_t kind = ld32(fr + F_KIND);
        int status = GD_OK;
        int bracket = 0, newest_hit = 0;
        if (kind == KIND_NONE) {
            status = GD_NO_CACHE;
        } else if (kind == KIND_STATIC) {
            if (ld32(fr + F_COUNT) == 0) status = GD_EMPTY;
            else sample_load(seg_slot(s, fr, 0), &c->lo);
        } else if (kind == KIND_DYNAMIC) {
            uint32_t start = ld32(fr + F_START), count = ld32(fr + F_COUNT);
            if (start >= s->ring_capacity || count > s->ring_capacity) {
                status = GD_CORRUPT;
            } else if (count == 0) {
                status = GD_EMPTY;
            } else if (time == 0) {
                sample_at(s, fr, start, count - 1, &c->lo);
            } else if (count == 1) {
                sample_at(s, fr, start, 0, &c->lo);
                if (c->lo.stamp != time) {
                    status = GD_EXTRAP_ONLY;
                    *t1 = c->lo.stamp;
                }
            } else {
                int64_t newest = stamp_at(s, fr, start, count - 1), oldest = stamp_at(s, fr, start, 0);
                if (time == newest) {
                    sample_at(s, fr, start, count - 1, &c->lo);
                    newest_hit = 1;
                } else if (time == oldest) {
                    sample_at(s, fr, start, 0, &c->lo);
                } else if (time > newest) {
                    status = GD_EXTRAP_FUTURE;
                    *t1 = newest;
                } else if (time < oldest) {
                    status = GD_EXTRAP_PAST;
                    *t1 = oldest;
                } else {
                    /* tf2 findClosest: `one` is the first sample, newest first, with stamp <= time
                     * (here the largest such i; among equal stamps the latest insert), `two` the
                     * next newer; oldest < time < newest so 0 <= i <= count-2 */
                    uint32_t lo = 0, hi = count - 1;
                    while (hi - lo > 1) {
                        uint32_t mid = lo + (hi - lo) / 2;
                        if (stamp_at(s, fr, start, mid) <= time) lo = mid;
                        else hi = mid;
                    }
                    sample_at(s, fr, start, lo, &c->lo);
                    sample_at(s, fr, start, lo + 1, &c->hi);
                    /* at the oldest stamp tf2 takes ring[0], the first of the samples there */
                    c->lo_is_oldest = (c->lo.stamp == oldest);
                    bracket = 1;
                }
            }
        } else {
            status = GD_CORRUPT;
        }
        if (seq_read_retry(fr, seq)) {
            if (seg_backoff(&b) < 0) break;
            continue;
        }
        /* consistent from here on */
        if (status == GD_NO_CACHE) { /* a frame known only as a parent: kept while its seq holds */
            c->kind = KIND_NONE;
            c->seq = seq;
            c->valid = 1;
        }
        if (status != GD_OK) return status;
        if (!walk_parent_ok(ctx, c->lo.parent) || (bracket && !walk_parent_ok(ctx, c->hi.parent))) return GD_CORRUPT;
        c->kind = kind;
        c->seq = seq;
        c->has_hi = bracket;
        c->lo_is_newest = 0;
        c->valid = 1;
        if (kind == KIND_STATIC) {
            *out = c->lo;
            out->stamp = time;
        } else if (bracket) {
            /* the bracket tf2's findClosest gives: lo.stamp <= time < hi.stamp (stamps out of order) */
            if (!(c->lo.stamp <= time && time < c->hi.stamp)) return GD_CORRUPT;
            if (!bracket_in_range(c)) { /* and not kept: the cached path would interpolate it */
                c->valid = 0;
                return GD_CORRUPT;
            }
            slerp_prepare(c);
            if (c->lo.parent == c->hi.parent) interpolate(c, time, out);
            else *out = c->lo;
        } else {
            /* a single sample is reusable only as the newest, for lookups at its own stamp */
            c->valid = newest_hit;
            c->lo_is_newest = newest_hit;
            *out = c->lo;
        }
        return GD_OK;
    }
    return GD_CONTENDED;
}

static int frame_latest_read(walk_ctx_t *ctx, int64_t *stamp, uint32_t *parent, cursor_t *c, uint8_t *fr);

/* frame_latest with the cursor's answer inlined (the walks call this one). */
static inline int frame_latest_fast(walk_ctx_t *ctx, uint32_t id, int64_t *stamp, uint32_t *parent) {
    uint8_t *fr = seg_frame(ctx->seg, id - 1);
    cursor_t *c = cursor_for(ctx, id);
    if (c->latest_valid && ld64_acq(fr + F_SEQ) == c->latest_seq) {
        *stamp = c->latest_stamp;
        *parent = c->latest_parent;
        return c->latest_status;
    }
    return frame_latest_read(ctx, stamp, parent, c, fr);
}

int frame_latest(walk_ctx_t *ctx, uint32_t id, int64_t *stamp, uint32_t *parent) {
    return frame_latest_fast(ctx, id, stamp, parent);
}

/* frame_latest's read of the frame under its seqlock, refilling the cursor. */
__attribute__((noinline)) static int frame_latest_read(walk_ctx_t *ctx, int64_t *stamp, uint32_t *parent,
                                                       cursor_t *c, uint8_t *fr) {
    const seg_t *s = ctx->seg;
    for (backoff_t b = {0, 0, ctx->contended_ns};; ) {
        uint64_t seq = seq_read_begin(fr);
        if (seq & 1) {
            if (seg_backoff(&b) < 0) break;
            continue;
        }
        uint32_t kind = ld32(fr + F_KIND);
        int status = GD_OK;
        int64_t st = 0;
        uint32_t par = 0;
        if (kind == KIND_NONE) {
            status = GD_NO_CACHE;
        } else if (kind == KIND_STATIC) {
            if (ld32(fr + F_COUNT) != 0) par = ld32(seg_slot(s, fr, 0) + S_PARENT);
        } else if (kind == KIND_DYNAMIC) {
            uint32_t start = ld32(fr + F_START), count = ld32(fr + F_COUNT);
            if (start >= s->ring_capacity || count > s->ring_capacity) {
                status = GD_CORRUPT;
            } else if (count > 0) {
                uint8_t *slot = seg_slot(s, fr, ring_pos(s, start, count - 1));
                st = (int64_t)ld64(slot + S_STAMP);
                par = ld32(slot + S_PARENT);
            }
        } else {
            status = GD_CORRUPT;
        }
        if (seq_read_retry(fr, seq)) {
            if (seg_backoff(&b) < 0) break;
            continue;
        }
        if (status == GD_OK && !walk_parent_ok(ctx, par)) status = GD_CORRUPT;
        *stamp = st;
        *parent = par;
        if (status == GD_OK || status == GD_NO_CACHE) {
            c->latest_valid = 1;
            c->latest_status = status;
            c->latest_seq = seq;
            c->latest_stamp = st;
            c->latest_parent = par;
        }
        return status;
    }
    return GD_CONTENDED;
}

/* ---------------------------------------------------------------- frame resolution */

/* The shared frame of the same name as local frame L (0: none), for an emptied local cache. */
static inline uint32_t walk_twin(const walk_ctx_t *ctx, uint32_t L) {
    return ctx->l2s && L < ctx->l2c_n ? ctx->l2s[L] : 0;
}

/* frame_get for a canonical id: a local frame is read from the overlay's segment, and the
 * parent it names is mapped to its canonical id. Without an overlay this is frame_get.
 * An emptied local cache gives way to its shared twin when that one has a cache (lookup.h). */
static inline int walk_get(walk_ctx_t *ctx, uint32_t id, int64_t time, sample_t *buf, const sample_t **res,
                           int64_t *t1, int memo) {
    if (!ctx->ov) return frame_get(ctx, id, time, buf, res, t1, memo);
    int local = id > SHMTF_LOCAL_BASE;
    int gd = local ? frame_get(ctx->ov, id - SHMTF_LOCAL_BASE, time, buf, res, t1, memo)
                   : frame_get(ctx, id, time, buf, res, t1, memo);
    if (gd == GD_EMPTY && local) {
        uint32_t S = walk_twin(ctx, id - SHMTF_LOCAL_BASE);
        int sg = S ? frame_get(ctx, S, time, buf, res, t1, memo) : GD_NO_CACHE;
        if (sg != GD_NO_CACHE) {
            gd = sg;
            local = 0;
        }
    }
    if (gd == GD_OK) { /* the parent made canonical in a copy: the cursor keeps the raw id */
        if (*res != buf) *buf = **res;
        buf->parent = walk_canon(ctx, local, buf->parent);
        *res = buf;
    }
    return gd;
}

static inline int walk_latest_i(walk_ctx_t *ctx, uint32_t id, int64_t *stamp, uint32_t *parent) {
    if (!ctx->ov) return frame_latest_fast(ctx, id, stamp, parent);
    int local = id > SHMTF_LOCAL_BASE;
    int gd = local ? frame_latest_fast(ctx->ov, id - SHMTF_LOCAL_BASE, stamp, parent)
                   : frame_latest_fast(ctx, id, stamp, parent);
    if (gd == GD_OK && local && *parent == 0) { /* an empty local cache (a sample names a parent) */
        uint32_t S = walk_twin(ctx, id - SHMTF_LOCAL_BASE);
        int64_t st;
        uint32_t par;
        int sg = S ? frame_latest(ctx, S, &st, &par) : GD_NO_CACHE;
        if (sg != GD_NO_CACHE) {
            gd = sg;
            local = 0;
            *stamp = st;
            *parent = par;
        }
    }
    if (gd == GD_OK) *parent = walk_canon(ctx, local, *parent);
    return gd;
}

int walk_latest(walk_ctx_t *ctx, uint32_t id, int64_t *stamp, uint32_t *parent) {
    return walk_latest_i(ctx, id, stamp, parent);
}

/* ---------------------------------------------------------------- the walk */

typedef struct {
    double src_t[3], src_q[4], tgt_t[3], tgt_q[4];
    int src_n, tgt_n; /* legs accumulated on each side */
} accum_t;

static void accum_init(accum_t *a) {
    for (int i = 0; i < 3; i++) a->src_t[i] = a->tgt_t[i] = 0.0;
    for (int i = 0; i < 4; i++) a->src_q[i] = a->tgt_q[i] = i == 3 ? 1.0 : 0.0;
    a->src_n = a->tgt_n = 0;
}

static inline void accum_step(accum_t *a, const sample_t *st, int source) {
    if (source) accum_side(st->t, st->q, a->src_t, a->src_q, a->src_n++);
    else accum_side(st->t, st->q, a->tgt_t, a->tgt_q, a->tgt_n++);
}

static void accum_finalize(const accum_t *a, int end, xform_t *out) {
    double rt[3], rq[4];
    accum_result(accum_ending(end, a->src_n, a->tgt_n), a->src_t, a->src_q, a->tgt_t, a->tgt_q, rt, rq);
    xform_from_tq(out, rt, rq);
}

static int fail_frame(walk_err_t *err, int gd, uint32_t id) {
    err->code = gd == GD_CORRUPT ? WALK_CORRUPT : WALK_CONTENDED;
    err->frame = id;
    return err->code;
}

/* tf2 BufferCore::getLatestCommonTime */
static int latest_common_time(walk_ctx_t *ctx, uint32_t target, uint32_t source, int64_t *time,
                              walk_err_t *err) {
    /* the source chain's stamps and parents: on the stack for a short chain (reaching a
     * thread-local array costs a __tls_get_addr call per use in a shared library), moved to
     * the thread's arrays past SHORT frames */
    enum { MAXC = SHMTF_MAX_GRAPH_DEPTH + 2, SHORT = 32 };
    static _Thread_local int64_t long_time[MAXC];
    static _Thread_local uint32_t long_parent[MAXC];
    int64_t short_time[SHORT];
    uint32_t short_parent[SHORT];
    int64_t *lct_time = short_time;
    uint32_t *lct_parent = short_parent;
    uint32_t n = 0;
    int64_t stamp;
    uint32_t parent;
    int64_t common = INT64_MAX;
    uint32_t frame = source, depth = 0;
    while (frame != 0) {
        int gd = walk_latest_i(ctx, frame, &stamp, &parent);
        if (gd == GD_NO_CACHE) break;
        if (gd != GD_OK) return fail_frame(err, gd, frame);
        if (parent == 0) break;
        if (stamp != 0 && stamp < common) common = stamp;
        if (n == SHORT && lct_time == short_time) {
            lct_time = long_time;
            lct_parent = long_parent;
            memcpy(lct_time, short_time, sizeof short_time);
            memcpy(lct_parent, short_parent, sizeof short_parent);
        }
        lct_time[n] = stamp;
        lct_parent[n] = parent;
        n++;
        frame = parent;
        if (frame == target) {
            *time = common == INT64_MAX ? 0 : common;
            return WALK_OK;
        }
        ++depth;
        if (depth > SHMTF_MAX_GRAPH_DEPTH) return err->code = WALK_LOOP;
    }
    frame = target;
    depth = 0;
    common = INT64_MAX;
    uint32_t common_parent = 0;
    for (;;) {
        int gd = walk_latest_i(ctx, frame, &stamp, &parent);
        if (gd == GD_NO_CACHE) break;
        if (gd != GD_OK) return fail_frame(err, gd, frame);
        if (parent == 0) break;
        if (stamp != 0 && stamp < common) common = stamp;
        int found = 0;
        for (uint32_t i = 0; i < n; i++) {
            if (lct_parent[i] == parent) {
                found = 1;
                break;
            }
        }
        if (found) {
            common_parent = parent;
            break;
        }
        frame = parent;
        if (frame == source) {
            *time = common == INT64_MAX ? 0 : common;
            return WALK_OK;
        }
        ++depth;
        if (depth > SHMTF_MAX_GRAPH_DEPTH) return err->code = WALK_LOOP;
    }
    if (common_parent == 0) return err->code = WALK_CONNECTIVITY;
    for (uint32_t i = 0; i < n; i++) {
        if (lct_time[i] != 0 && lct_time[i] < common) common = lct_time[i];
        if (lct_parent[i] == common_parent) break;
    }
    *time = common == INT64_MAX ? 0 : common;
    return WALK_OK;
}

/* tf2 BufferCore::getLatestCommonTime for two valid ids, the equal-ids case included. */
int shmtf_latest_common_time(walk_ctx_t *ctx, uint32_t target, uint32_t source, int64_t *time, walk_err_t *err) {
    err->code = WALK_OK;
    err->gd = GD_EMPTY;
    if (target == source) {
        int64_t stamp = 0;
        uint32_t parent;
        int gd = walk_latest(ctx, source, &stamp, &parent);
        if (gd == GD_CORRUPT || gd == GD_CONTENDED) return fail_frame(err, gd, source);
        *time = gd == GD_OK ? stamp : 0;
        return WALK_OK;
    }
    return latest_common_time(ctx, target, source, time, err);
}

static int extrapolation(walk_err_t *err, int gd, int64_t t0, int64_t t1) {
    err->code = WALK_EXTRAPOLATION;
    err->gd = gd;
    err->t0 = t0;
    err->t1 = t1;
    return WALK_EXTRAPOLATION;
}

/* tf2 BufferCore::walkToTopParent with a TransformAccum. */
int shmtf_lookup(walk_ctx_t *ctx, uint32_t target, uint32_t source, int64_t time, xform_t *out,
                 int64_t *time_out, walk_err_t *err) {
    err->code = WALK_OK;
    err->gd = GD_EMPTY;
    if (source == target) {
        xform_identity(out);
        *time_out = time;
        return WALK_OK;
    }
    int latest = time == 0;
    if (latest) {
        int rc = latest_common_time(ctx, target, source, &time, err);
        if (rc != WALK_OK) return rc;
    }
    *time_out = time;
    accum_t acc;
    accum_init(&acc);
    sample_t buf;              /* a sample read or interpolated here */
    const sample_t *st = &buf; /* the current frame's: buf or a cursor's own */
    uint32_t frame = source, top_parent = frame, depth = 0;
    int maybe_extrapolated = 0;
    int src_gd = GD_EMPTY;
    int64_t src_t1 = 0;
    while (frame != 0) {
        int64_t t1 = 0;
        int gd = walk_get(ctx, frame, time, &buf, &st, &t1, latest);
        if (gd == GD_NO_CACHE) {
            top_parent = frame;
            break;
        }
        if (gd == GD_CORRUPT || gd == GD_CONTENDED) return fail_frame(err, gd, frame);
        uint32_t parent = gd == GD_OK ? st->parent : 0;
        if (parent == 0) {
            top_parent = frame;
            maybe_extrapolated = 1;
            src_gd = gd;
            src_t1 = t1;
            break;
        }
        if (frame == target) {
            accum_finalize(&acc, END_TARGET_PARENT_OF_SOURCE, out);
            return WALK_OK;
        }
        accum_step(&acc, st, 1);
        top_parent = frame;
        frame = parent;
        ++depth;
        if (depth > SHMTF_MAX_GRAPH_DEPTH) return err->code = WALK_LOOP;
    }
    frame = target;
    depth = 0;
    while (frame != top_parent) {
        int64_t t1 = 0;
        int gd = walk_get(ctx, frame, time, &buf, &st, &t1, latest);
        if (gd == GD_NO_CACHE) break;
        if (gd == GD_CORRUPT || gd == GD_CONTENDED) return fail_frame(err, gd, frame);
        uint32_t parent = gd == GD_OK ? st->parent : 0;
        if (parent == 0) return extrapolation(err, gd, time, t1);
        if (frame == source) {
            accum_finalize(&acc, END_SOURCE_PARENT_OF_TARGET, out);
            return WALK_OK;
        }
        accum_step(&acc, st, 0);
        frame = parent;
        ++depth;
        if (depth > SHMTF_MAX_GRAPH_DEPTH) return err->code = WALK_LOOP;
    }
    if (frame != top_parent) {
        if (maybe_extrapolated) return extrapolation(err, src_gd, time, src_t1);
        return err->code = WALK_CONNECTIVITY;
    }
    accum_finalize(&acc, END_FULL, out);
    return WALK_OK;
}

/* ---------------------------------------------------------------- inspection */

int frame_read_info(const seg_t *s, uint32_t id, frame_info_t *info) {
    uint8_t *fr = seg_frame(s, id - 1);
    for (backoff_t b = {0, 0, 0};; ) {
        uint64_t seq = seq_read_begin(fr);
        if (seq & 1) {
            if (seg_backoff(&b) < 0) break;
            continue;
        }
        int status = GD_OK;
        memset(info, 0, sizeof *info);
        info->kind = ld32(fr + F_KIND);
        info->inserts = ld64(fr + F_INSERTS);
        info->last_insert_ns = ld64(fr + F_LAST_INSERT_NS);
        info->auth_len = ld32(fr + F_AUTH_LEN);
        info->other_auth_len = ld32(fr + F_OTHER_AUTH_LEN);
        info->auth_changes = ld64(fr + F_AUTH_CHANGES);
        if (info->auth_len >= SHMTF_AUTHORITY_CAPACITY || info->other_auth_len >= SHMTF_AUTHORITY_CAPACITY) {
            status = GD_CORRUPT;
        } else {
            for (uint32_t i = 0; i < info->auth_len; i++)
                info->authority[i] = (char)atomic_load_explicit((_Atomic uint8_t *)(fr + F_AUTHORITY + i),
                                                                memory_order_relaxed);
            for (uint32_t i = 0; i < info->other_auth_len; i++)
                info->other_authority[i] = (char)atomic_load_explicit(
                    (_Atomic uint8_t *)(fr + F_OTHER_AUTHORITY + i), memory_order_relaxed);
        }
        uint32_t start = ld32(fr + F_START), count = ld32(fr + F_COUNT);
        if (info->kind == KIND_STATIC) {
            info->count = count ? 1 : 0;
            if (count) {
                sample_load(seg_slot(s, fr, 0), &info->newest);
                info->oldest = info->newest;
            }
        } else if (info->kind == KIND_DYNAMIC) {
            if (start >= s->ring_capacity || count > s->ring_capacity) {
                status = GD_CORRUPT;
            } else {
                info->count = count;
                if (count) {
                    sample_at(s, fr, start, count - 1, &info->newest);
                    sample_at(s, fr, start, 0, &info->oldest);
                }
            }
        } else if (info->kind != KIND_NONE) {
            status = GD_CORRUPT;
        }
        if (seq_read_retry(fr, seq)) {
            if (seg_backoff(&b) < 0) break;
            continue;
        }
        return status;
    }
    return GD_CONTENDED;
}

int frame_read_samples(const seg_t *s, uint32_t id, sample_t *out, uint32_t cap) {
    uint8_t *fr = seg_frame(s, id - 1);
    for (backoff_t b = {0, 0, 0};; ) {
        uint64_t seq = seq_read_begin(fr);
        if (seq & 1) {
            if (seg_backoff(&b) < 0) break;
            continue;
        }
        uint32_t kind = ld32(fr + F_KIND);
        uint32_t start = ld32(fr + F_START), count = ld32(fr + F_COUNT);
        int n = 0;
        int status = GD_OK;
        if (kind == KIND_STATIC) {
            if (count && cap) {
                sample_load(seg_slot(s, fr, 0), &out[0]);
                n = 1;
            }
        } else if (kind == KIND_DYNAMIC) {
            if (start >= s->ring_capacity || count > s->ring_capacity) status = GD_CORRUPT;
            else
                for (uint32_t i = 0; i < count && i < cap; i++) sample_at(s, fr, start, i, &out[n++]);
        } else if (kind != KIND_NONE) {
            status = GD_CORRUPT;
        }
        if (seq_read_retry(fr, seq)) {
            if (seg_backoff(&b) < 0) break;
            continue;
        }
        return status == GD_OK ? n : -status;
    }
    return -GD_CONTENDED;
}
