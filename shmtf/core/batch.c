/*
 * Batch lookups (batch.h): plan the chain once, copy each frame's samples over the span,
 * then run tf2's interpolation and accumulation over blocks of stamps.
 *
 * The per-stamp arithmetic is tfmath.h's, called lane by lane on structure-of-arrays
 * blocks so that the compiler vectorises it; the operations and their order are those of
 * shmtf_lookup, so each lane rounds exactly as the scalar lookup does. What cannot be
 * vectorised exactly (libm's sine for wide slerps, the non-positive-trace branch of
 * tf2's matrix-to-quaternion) is done per lane, in scalar, by the same functions.
 */
#include <stdlib.h>

#include "batch.h"
#include "tfmath.h"

#define BLOCK 32 /* stamps per block: the block's working arrays stay in L1 */

#define ALWAYS_INLINE static inline __attribute__((always_inline))

/* The loops that vectorise are compiled for several vector widths on x86-64, the choice made
 * at run time; elsewhere (aarch64: NEON) once. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define VECTOR_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#endif
#endif
#ifndef VECTOR_CLONES
#define VECTOR_CLONES
#endif

/* d as a double, exactly, for 0 <= d < 2^52: the bits of 2^52 + d, less 2^52. Unlike a
 * conversion from int64, this vectorises without AVX-512, and it rounds the same (not at all). */
ALWAYS_INLINE double u52_to_double(uint64_t d) {
    uint64_t bits = d | UINT64_C(0x4330000000000000);
    double x;
    memcpy(&x, &bits, sizeof x);
    return x - 4503599627370496.0;
}

/* Per-lane working arrays of one block. */
typedef struct {
    /* the bracket of the leg being interpolated, and (unsorted stamps) where it was guessed */
    int64_t k[BLOCK];
    int32_t guess[BLOCK];
    /* the lanes' bracket records, transposed: field f of lane j at rec[f][j] */
    double rec[R_SIZE][BLOCK] __attribute__((aligned(64)));
    /* the leg's sample at each stamp */
    double st_t[3][BLOCK], st_q[4][BLOCK];
    /* tf2's TransformAccum, source side and target side */
    double src_t[3][BLOCK], src_q[4][BLOCK], tgt_t[3][BLOCK], tgt_q[4][BLOCK];
    /* the result */
    double rt[3][BLOCK], m[9][BLOCK], q[4][BLOCK], trace[BLOCK];
} block_t;

/* ---------------------------------------------------------------- planning */

VECTOR_CLONES
int batch_scan(const int64_t *restrict stamps, size_t n, int64_t *tmin, int64_t *tmax, int *sorted) {
    int64_t lo = stamps[0], hi = stamps[0];
    int zero = 0, unsorted = 0;
    for (size_t i = 0; i < n; i++) {
        int64_t t = stamps[i];
        lo = t < lo ? t : lo;
        hi = t > hi ? t : hi;
        zero |= t == 0;
    }
    for (size_t i = 0; i + 1 < n; i++) unsorted |= stamps[i + 1] < stamps[i];
    *tmin = lo;
    *tmax = hi;
    *sorted = !unsorted;
    return zero;
}

void batch_plan_init(batch_plan_t *p) { memset(p, 0, sizeof *p); }

void batch_plan_free(batch_plan_t *p) {
    for (int i = 0; i <= BATCH_MAX_LEGS; i++) {
        free(p->legs[i].mem);
        p->legs[i].mem = NULL;
        p->legs[i].cap = 0;
    }
}

static size_t leg_bytes(uint32_t n) {
    size_t m = (size_t)n + 1;
    return 64 + m * R_SIZE * sizeof(double) + m * sizeof(int64_t) + m * sizeof(double) + m;
}

void batch_plan_trim(batch_plan_t *p, size_t max_bytes) {
    size_t total = 0;
    for (int i = 0; i <= BATCH_MAX_LEGS; i++)
        if (p->legs[i].mem) total += leg_bytes(p->legs[i].cap);
    if (total > max_bytes) batch_plan_free(p);
}

static int leg_reserve(batch_leg_t *L, uint32_t n) {
    if (n <= L->cap) return 0;
    size_t m = (size_t)n + 1;
    unsigned char *mem = malloc(leg_bytes(n));
    if (!mem) return -1;
    free(L->mem);
    L->mem = mem;
    L->cap = n;
    unsigned char *aligned = mem + (64 - (uintptr_t)mem % 64); /* records start on a cache line */
    L->rec = (double *)(void *)aligned;
    L->stamp = (int64_t *)(void *)(L->rec + m * R_SIZE);
    L->den = (double *)(void *)(L->stamp + m);
    L->ready = (unsigned char *)(L->den + m);
    return 0;
}

static inline int64_t ring_stamp(const seg_t *s, uint8_t *fr, uint32_t start, uint32_t i) {
    return (int64_t)ld64(seg_slot(s, fr, ring_pos(s, start, i)) + S_STAMP);
}

/* Largest i in [0, count) with stamp(i) <= t, given stamp(0) <= t. */
static uint32_t ring_find_le(const seg_t *s, uint8_t *fr, uint32_t start, uint32_t count, int64_t t) {
    uint32_t lo = 0, hi = count;
    while (hi - lo > 1) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (ring_stamp(s, fr, start, mid) <= t) lo = mid;
        else hi = mid;
    }
    return lo;
}

/*
 * A dynamic leg's copy of n samples, made ready to run: stamps checked, the sentinels, and
 * every bracket's interpolation denominator. When the stamps are at least as many as the
 * samples, nearly every bracket will be used, so its slerp constants are worked out here,
 * in loops over all brackets, where they vectorise (the arc cosine too, by tfmath.h's
 * series; libm only for the rare wide bracket). Returns 0 if the copy cannot be run.
 */
VECTOR_CLONES
static int leg_prepare(batch_leg_t *restrict L, size_t nstamps) {
    const uint32_t n = L->n, nb = n - 1; /* n >= 2 samples, nb brackets */
    int64_t *restrict st = L->stamp;
    double *restrict den = L->den, *restrict rec = L->rec;
    int bad = 0;
    /* format v2: stamps never decrease; several samples may share one. A bracket (k, k + 1) of
     * equal stamps is never one a stamp falls into (the search takes the last sample at a stamp),
     * so its zero denominator is never divided by. A copy of one stamp only: the per-stamp path.
     * With st[nb] - st[0] (exact as unsigned) under 2^52, every difference of two stamps of the
     * copy, and of a stamp in [st[0], st[nb]] and one of the copy, fits (the kernel's signed
     * subtractions below and in leg_brackets/leg_interpolate). The sentinel st[n] = INT64_MAX must
     * be above every stamp, or a bracket search runs past the copy: a stored INT64_MAX (a damaged
     * segment) takes the per-stamp path. */
    for (uint32_t i = 0; i < nb; i++) bad |= st[i + 1] < st[i];
    if (bad || st[nb] == st[0] || st[nb] == INT64_MAX ||
        (uint64_t)st[nb] - (uint64_t)st[0] >= (UINT64_C(1) << 52))
        return 0;
    for (uint32_t i = 0; i < nb; i++) den[i] = u52_to_double((uint64_t)(st[i + 1] - st[i]));
    L->inv_step = (double)nb / (double)(st[nb] - st[0]);
    st[n] = INT64_MAX;
    /* bracket n - 1 is only ever the newest sample, taken as it is */
    double *last = rec + (size_t)nb * R_SIZE;
    memcpy(last + R_T_HI, last + R_T_LO, 3 * sizeof(double));
    memcpy(last + R_Q_HI, last + R_Q_LO, 4 * sizeof(double));
    last[R_THETA] = 0.0;
    last[R_INV_SIN] = 0.0;
    den[nb] = 1.0;
    L->sin_level = SIN_LEVEL_SHORT;
    L->all_ready = (size_t)n <= nstamps;
    if (!L->all_ready) {
        memset(L->ready, 0, nb);
        L->ready[nb] = 1;
        return 1;
    }
    /* slerp_constants, step by step over all brackets; the sign goes into the newer rotation */
    for (uint32_t i = 0; i < nb; i++) {
        double *r = rec + (size_t)i * R_SIZE, sign;
        r[R_THETA] = slerp_cos(r + R_Q_LO, r + R_Q_HI, &sign);
        for (int c = 0; c < 4; c++) r[R_Q_HI + c] *= sign;
    }
    /* slerp_theta: the series in a vector loop over chunks, libm for the few that need it */
    enum { CHUNK = 64 };
    for (uint32_t i0 = 0; i0 < nb; i0 += CHUNK) {
        uint32_t cn = nb - i0 < CHUNK ? nb - i0 : CHUNK;
        double x[CHUNK], th[CHUNK];
        int far = 0;
        for (uint32_t j = 0; j < cn; j++) x[j] = rec[(size_t)(i0 + j) * R_SIZE + R_THETA];
        for (uint32_t j = 0; j < cn; j++) {
            far |= x[j] < ACOS_SERIES_MIN;
            th[j] = slerp_theta_near(x[j]);
        }
        if (far)
            for (uint32_t j = 0; j < cn; j++)
                if (x[j] < ACOS_SERIES_MIN) th[j] = slerp_theta(x[j]);
        for (uint32_t j = 0; j < cn; j++) rec[(size_t)(i0 + j) * R_SIZE + R_THETA] = th[j];
    }
    double widest = 0.0; /* theta is in [0, pi] */
    for (uint32_t i = 0; i < nb; i++) {
        double *r = rec + (size_t)i * R_SIZE, x = r[R_THETA];
        widest = x > widest ? x : widest;
        r[R_INV_SIN] = x == 0.0 ? 0.0 : 1.0 / sin_series(x);
    }
    L->sin_level = sin_level(widest);
    if (L->sin_level == SIN_LEVEL_LIBM) {
        for (uint32_t i = 0; i < nb; i++) {
            double *r = rec + (size_t)i * R_SIZE;
            r[R_INV_SIN] = slerp_inv_sin(r[R_THETA]);
        }
    }
    return 1;
}

enum { LEG_OK, LEG_ROOT, LEG_NO };

/*
 * Read frame `id` for every stamp in [tmin, tmax]: LEG_ROOT for a frame with no cache,
 * LEG_OK when one parent answers the whole span (static, or dynamic with the span inside
 * its cache), LEG_NO for anything else (the per-stamp path then decides, and raises).
 */
static int leg_read(walk_ctx_t *ctx, uint32_t id, int64_t tmin, int64_t tmax, size_t nstamps,
                    batch_leg_t *L, uint32_t *parent_out) {
    /* an overlay walk (lookup.h): a Buffer's local frame is read from the local segment */
    walk_ctx_t *top = ctx;
    int local = ctx->ov && id > SHMTF_LOCAL_BASE;
    if (local) {
        ctx = ctx->ov;
        id -= SHMTF_LOCAL_BASE;
    } else if (id > SHMTF_LOCAL_BASE) {
        return LEG_NO;
    }
    const seg_t *s = ctx->seg;
    uint8_t *fr = seg_frame(s, id - 1);
    uint32_t parent = 0, n = 0, a = 0, b = 0, count = 0;
    int mixed = 0;
    for (backoff_t bo = {0, 0, 0};;) {
        uint64_t seq = seq_read_begin(fr);
        if (seq & 1) {
            if (seg_backoff(&bo) < 0) return LEG_NO;
            continue;
        }
        uint32_t kind = ld32(fr + F_KIND);
        int status = LEG_OK;
        mixed = 0;
        if (kind == KIND_NONE) {
            status = LEG_ROOT;
        } else if (kind == KIND_STATIC) {
            if (ld32(fr + F_COUNT) == 0) {
                status = LEG_NO;
            } else {
                sample_t st;
                sample_load(seg_slot(s, fr, 0), &st);
                memcpy(L->st_t, st.t, sizeof st.t);
                memcpy(L->st_q, st.q, sizeof st.q);
                parent = st.parent;
            }
        } else if (kind == KIND_DYNAMIC) {
            uint32_t start = ld32(fr + F_START);
            count = ld32(fr + F_COUNT);
            int64_t oldest = 0, newest = 0;
            if (start >= s->ring_capacity || count > s->ring_capacity || count < 2) {
                status = LEG_NO;
            } else {
                oldest = ring_stamp(s, fr, start, 0);
                newest = ring_stamp(s, fr, start, count - 1);
                if (tmin < oldest || tmax > newest) status = LEG_NO;
            }
            if (status == LEG_OK) {
                /* at the oldest stamp tf2 takes ring[0]: the copy must begin there */
                a = tmin == oldest ? 0 : ring_find_le(s, fr, start, count, tmin);
                b = tmax == newest ? count - 1 : ring_find_le(s, fr, start, count, tmax) + 1;
                if (b >= count || b <= a) b = count - 1; /* a torn read; the retry below catches it */
                n = b - a + 1;
                /* copying pays when the span's samples are not many more than the stamps */
                if (n < 2 || (size_t)n > 8 * nstamps + 64 || leg_reserve(L, n) < 0) {
                    status = LEG_NO;
                } else {
                    /* slots pos.. to the ring's end, then from its start (a + n <= count) */
                    uint32_t pos = ring_pos(s, start, a), wrap = s->ring_capacity - pos;
                    const uint8_t *slot = seg_slot(s, fr, pos);
                    parent = ld32(slot + S_PARENT);
                    for (uint32_t i = 0; i < n; i++, slot += SHMTF_SAMPLE_SIZE) {
                        if (i == wrap) slot = seg_slot(s, fr, 0);
                        L->stamp[i] = (int64_t)ld64(slot + S_STAMP);
                        mixed |= ld32(slot + S_PARENT) != parent;
                        /* sample i is the older end of bracket i and the newer of bracket i - 1 */
                        double *r = L->rec + (size_t)i * R_SIZE;
                        for (int c = 0; c < 3; c++) r[R_T_LO + c] = ldf64(slot + S_T + 8 * c);
                        for (int c = 0; c < 4; c++) r[R_Q_LO + c] = ldf64(slot + S_Q + 8 * c);
                        if (i > 0) {
                            memcpy(r - R_SIZE + R_T_HI, r + R_T_LO, 3 * sizeof(double));
                            memcpy(r - R_SIZE + R_Q_HI, r + R_Q_LO, 4 * sizeof(double));
                        }
                    }
                }
            }
        } else {
            status = LEG_NO;
        }
        if (seq_read_retry(fr, seq)) {
            if (seg_backoff(&bo) < 0) return LEG_NO;
            continue;
        }
        if (status != LEG_OK) return status;
        L->is_static = kind == KIND_STATIC;
        break;
    }
    /* consistent from here on */
    if (parent == 0 || mixed || !walk_parent_ok(ctx, parent)) return LEG_NO;
    if (top->ov) parent = walk_canon(top, local, parent); /* the same for every sample: not mixed */
    if (!L->is_static) {
        L->n = n;
        /* not the span, corrupt (the scalar path says so), or a span whose stamp differences do
         * not fit the kernel's exact conversion (2^52 ns, 52 days: the per-stamp path serves it) */
        if (L->stamp[0] > tmin || L->stamp[n - 1] < tmax || !leg_prepare(L, nstamps)) return LEG_NO;
        L->oldest_in = a == 0;
        L->oldest_shared = a == 0 && L->stamp[1] == L->stamp[0];
        L->newest_in = b == count - 1;
        L->k = 0;
    }
    *parent_out = parent;
    return LEG_OK;
}

/* tf2 walkToTopParent's two loops, over frames instead of samples (see shmtf_lookup). */
int batch_plan(walk_ctx_t *ctx, uint32_t target, uint32_t source, int64_t tmin, int64_t tmax,
               size_t nstamps, batch_plan_t *p) {
    p->nlegs = 0;
    uint32_t frame = source, top = source, parent = 0, depth = 0;
    for (;;) {
        if (p->nlegs > BATCH_MAX_LEGS) return 0;
        batch_leg_t *L = &p->legs[p->nlegs];
        int r = leg_read(ctx, frame, tmin, tmax, nstamps, L, &parent);
        if (r == LEG_ROOT) {
            top = frame;
            break;
        }
        if (r != LEG_OK) return 0;
        if (frame == target) {
            p->end = END_TARGET_PARENT_OF_SOURCE;
            return 1;
        }
        L->source_side = 1;
        p->nlegs++;
        top = frame;
        frame = parent;
        if (++depth > SHMTF_MAX_GRAPH_DEPTH) return 0;
    }
    frame = target;
    depth = 0;
    while (frame != top) {
        if (p->nlegs > BATCH_MAX_LEGS) return 0;
        batch_leg_t *L = &p->legs[p->nlegs];
        int r = leg_read(ctx, frame, tmin, tmax, nstamps, L, &parent);
        if (r == LEG_ROOT) break;
        if (r != LEG_OK) return 0;
        if (frame == source) {
            p->end = END_SOURCE_PARENT_OF_TARGET;
            return 1;
        }
        L->source_side = 0;
        p->nlegs++;
        frame = parent;
        if (++depth > SHMTF_MAX_GRAPH_DEPTH) return 0;
    }
    if (frame != top) return 0;
    p->end = END_FULL;
    return 1;
}

/* ---------------------------------------------------------------- running */

/* Largest k in [lo, hi] with stamp[k] <= t, given stamp[lo] <= t. */
static inline uint32_t bisect_le(const int64_t *stamp, uint32_t lo, uint32_t hi, int64_t t) {
    while (lo < hi) {
        uint32_t mid = lo + (hi - lo + 1) / 2;
        if (stamp[mid] <= t) lo = mid;
        else hi = mid - 1;
    }
    return lo;
}

/* The bracket of t when a guess k was wrong: step a few times, then bisect what is left. */
static __attribute__((noinline, cold)) uint32_t leg_correct(const batch_leg_t *L, uint32_t k, int64_t t) {
    const int64_t *st = L->stamp; /* st[n] is INT64_MAX, and st[0] <= t */
    if (st[k] > t) {
        for (int i = 0; i < 4 && k > 0 && st[k] > t; i++) k--;
        return st[k] > t ? bisect_le(st, 0, k, t) : k;
    }
    for (int i = 0; i < 4 && st[k + 1] <= t; i++) k++;
    return st[k + 1] <= t ? bisect_le(st, k + 1, L->n - 1, t) : k;
}

/* A bracket first used here gets its slerp constants (legs planned without them). */
ALWAYS_INLINE void leg_make_ready(batch_leg_t *L, uint32_t k) {
    if (L->ready[k]) return;
    double *r = L->rec + (size_t)k * R_SIZE, sign;
    int same;
    slerp_constants(r + R_Q_LO, r + R_Q_HI, &r[R_THETA], &sign, &r[R_INV_SIN], &same);
    for (int c = 0; c < 4; c++) r[R_Q_HI + c] *= sign;
    int level = sin_level(r[R_THETA]);
    L->sin_level = level > L->sin_level ? level : L->sin_level;
    L->ready[k] = 1;
}

/*
 * tf2 findClosest answers a lookup at the oldest stamp with the oldest sample, ring[0], before
 * it searches; when several samples share that stamp the search would take the last of them.
 * Such lanes get bracket 0, where leg_interpolate takes sample 0 as it is.
 */
static __attribute__((noinline, cold)) void leg_oldest_first(batch_leg_t *L, const int64_t *stamps, int m,
                                                             block_t *B) {
    for (int j = 0; j < m; j++) {
        if (stamps[j] != L->stamp[0]) continue;
        B->k[j] = 0;
        if (!L->all_ready) leg_make_ready(L, 0);
    }
}

/*
 * Each lane's bracket of a dynamic leg: the largest k with stamp[k] <= t. Sorted stamps walk
 * forward from the last answer (over a whole batch, at most n steps). Unsorted ones are first
 * guessed, in a vector loop, where they would fall if the samples were evenly spaced; the
 * guess is checked, and in the rare case it is wrong, corrected. Returns whether every lane
 * has the same bracket, as a sweep's lanes nearly always have.
 */
ALWAYS_INLINE int leg_brackets(batch_leg_t *restrict L, const int64_t *restrict stamps, int m, int sorted,
                                block_t *restrict B) {
    const int64_t *st = L->stamp; /* st[n] is INT64_MAX */
    uint32_t k = L->k;
    if (sorted) {
        for (int j = 0; j < m; j++) {
            int64_t t = stamps[j];
            while (st[k + 1] <= t) k++;
            B->k[j] = k;
            if (!L->all_ready) leg_make_ready(L, k);
        }
        L->k = k;
        if (__builtin_expect(L->oldest_shared, 0)) leg_oldest_first(L, stamps, m, B);
        for (int j = m; j % 4; j++) B->k[j] = k; /* the transpose reads lanes in fours */
        return B->k[0] == k; /* sorted: the first and the last bracket bound the others */
    }
    /* every stamp is in [st[0], st[n - 1]], a span under 2^52 ns (leg_read) */
    const int64_t st0 = st[0];
    const double inv_step = L->inv_step, last = (double)(L->n - 1);
    for (int j = 0; j < m; j++) {
        double f = u52_to_double((uint64_t)(stamps[j] - st0)) * inv_step;
        f = f < last ? f : last;
        B->guess[j] = (int32_t)f;
    }
    for (int j = 0; j < m; j++) {
        int64_t t = stamps[j];
        uint32_t g = (uint32_t)B->guess[j];
        if (__builtin_expect(st[g] > t || st[g + 1] <= t, 0)) g = leg_correct(L, g, t);
        B->k[j] = g;
        if (!L->all_ready) leg_make_ready(L, g);
    }
    if (__builtin_expect(L->oldest_shared, 0)) leg_oldest_first(L, stamps, m, B);
    for (int j = m; j % 4; j++) B->k[j] = B->k[0]; /* the transpose reads lanes in fours */
    return 0;
}

/* mask ? a : b, bit for bit, as integer operations: GCC 12 does not vectorise a ?: whose arms
 * are loaded by index, and this does. */
ALWAYS_INLINE double pick(uint64_t mask, double a, double b) {
    uint64_t ia, ib;
    memcpy(&ia, &a, sizeof ia);
    memcpy(&ib, &b, sizeof ib);
    uint64_t r = (ia & mask) | (ib & ~mask);
    double d;
    memcpy(&d, &r, sizeof d);
    return d;
}

/* The sine of a leg's slerp angles, at the leg's level (a constant): every angle is at most the
 * leg's widest theta, so the function sin_slerp would pick is the level's. */
ALWAYS_INLINE double leg_sin(int level, double x) {
    if (level == SIN_LEVEL_SHORT) return sin_short(x);
    if (level == SIN_LEVEL_SERIES) return sin_series(x);
    return sin_slerp(x);
}

#if defined(__GNUC__) && !defined(__clang__)
typedef double v4d __attribute__((vector_size(32)));
typedef int64_t v4i __attribute__((vector_size(32)));
#define SHUFFLE2(a, b, i, j, k, l) __builtin_shuffle(a, b, (v4i){i, j, k, l})
#elif defined(__clang__)
typedef double v4d __attribute__((ext_vector_type(4)));
#define SHUFFLE2(a, b, i, j, k, l) __builtin_shufflevector(a, b, i, j, k, l)
#endif

/* Each lane's bracket record, into the block's rec[field][lane]: four lanes at a time, four
 * vectors of four fields each, transposed (what a gather would do, with a quarter of the
 * loads and shuffles). */
ALWAYS_INLINE void leg_gather(block_t *restrict B, const batch_leg_t *L, int m) {
    const double *rec = L->rec;
    for (int j = 0; j < m; j += 4) {
        const double *r0 = rec + B->k[j] * R_SIZE, *r1 = rec + B->k[j + 1] * R_SIZE;
        const double *r2 = rec + B->k[j + 2] * R_SIZE, *r3 = rec + B->k[j + 3] * R_SIZE;
        for (int f = 0; f < R_SIZE; f += 4) {
#ifdef SHUFFLE2
            v4d a0, a1, a2, a3;
            memcpy(&a0, r0 + f, sizeof a0);
            memcpy(&a1, r1 + f, sizeof a1);
            memcpy(&a2, r2 + f, sizeof a2);
            memcpy(&a3, r3 + f, sizeof a3);
            v4d lo01 = SHUFFLE2(a0, a1, 0, 4, 2, 6), hi01 = SHUFFLE2(a0, a1, 1, 5, 3, 7);
            v4d lo23 = SHUFFLE2(a2, a3, 0, 4, 2, 6), hi23 = SHUFFLE2(a2, a3, 1, 5, 3, 7);
            v4d c0 = SHUFFLE2(lo01, lo23, 0, 1, 4, 5), c1 = SHUFFLE2(hi01, hi23, 0, 1, 4, 5);
            v4d c2 = SHUFFLE2(lo01, lo23, 2, 3, 6, 7), c3 = SHUFFLE2(hi01, hi23, 2, 3, 6, 7);
            memcpy(&B->rec[f][j], &c0, sizeof c0);
            memcpy(&B->rec[f + 1][j], &c1, sizeof c1);
            memcpy(&B->rec[f + 2][j], &c2, sizeof c2);
            memcpy(&B->rec[f + 3][j], &c3, sizeof c3);
#else
            for (int c = 0; c < 4; c++) {
                B->rec[f + c][j] = r0[f + c];
                B->rec[f + c][j + 1] = r1[f + c];
                B->rec[f + c][j + 2] = r2[f + c];
                B->rec[f + c][j + 3] = r3[f + c];
            }
#endif
        }
    }
}

/*
 * tf2 TimeCache::interpolate, lane by lane (interpolate() in lookup.c), given each lane's
 * bracket. Every value is computed for every lane and then selected, so that the loop has
 * no branch and vectorises. `uniform` (a constant): every lane's bracket is the first lane's,
 * read from its record directly; otherwise each lane's record was gathered by leg_gather.
 * tf2 TimeCache::getData returns the oldest and the newest sample as they are: as bracket
 * numbers (-1: not in this copy), so that the test has no branch. The leg's sample at each
 * stamp goes to out_t, out_q.
 */
ALWAYS_INLINE void leg_interpolate(block_t *restrict B, const batch_leg_t *L, const int64_t *restrict stamps,
                                   int m, int level, int uniform, double (*out_t)[BLOCK], double (*out_q)[BLOCK]) {
    const int64_t *restrict st = L->stamp;
    const double *restrict den = L->den;
    const int64_t k_oldest = L->oldest_in ? 0 : -1, k_newest = L->newest_in ? (int64_t)L->n - 1 : -1;
    const int64_t t_oldest = st[0];
    const int64_t k0 = B->k[0];
    const double *restrict r0 = L->rec + k0 * R_SIZE;
    if (!uniform) leg_gather(B, L, m);
#define FIELD(f) (uniform ? r0[f] : B->rec[f][j])
    for (int j = 0; j < m; j++) {
        int64_t k = uniform ? k0 : B->k[j], t = stamps[j];
        uint64_t exact = ((k == k_oldest) & (t == t_oldest)) | (k == k_newest) ? ~UINT64_C(0) : 0;
        double ratio = u52_to_double((uint64_t)(t - st[k])) / den[k];
        double s = 1.0 - ratio;
        double lt0 = FIELD(R_T_LO), lt1 = FIELD(R_T_LO + 1), lt2 = FIELD(R_T_LO + 2);
        double v0 = lerp1(s, ratio, lt0, FIELD(R_T_HI));
        double v1 = lerp1(s, ratio, lt1, FIELD(R_T_HI + 1));
        double v2 = lerp1(s, ratio, lt2, FIELD(R_T_HI + 2));
        out_t[0][j] = pick(exact, lt0, v0);
        out_t[1][j] = pick(exact, lt1, v1);
        out_t[2][j] = pick(exact, lt2, v2);
        double theta = FIELD(R_THETA);
        uint64_t keep_q = exact | (theta == 0.0 ? ~UINT64_C(0) : 0);
        double a0 = (1.0 - ratio) * theta, a1 = ratio * theta;
        double s0 = leg_sin(level, a0), s1 = leg_sin(level, a1);
        double inv_sin = FIELD(R_INV_SIN);
        double lq0 = FIELD(R_Q_LO), lq1 = FIELD(R_Q_LO + 1), lq2 = FIELD(R_Q_LO + 2), lq3 = FIELD(R_Q_LO + 3);
        double w0 = slerp1_signed(lq0, FIELD(R_Q_HI), s0, s1, inv_sin);
        double w1 = slerp1_signed(lq1, FIELD(R_Q_HI + 1), s0, s1, inv_sin);
        double w2 = slerp1_signed(lq2, FIELD(R_Q_HI + 2), s0, s1, inv_sin);
        double w3 = slerp1_signed(lq3, FIELD(R_Q_HI + 3), s0, s1, inv_sin);
        out_q[0][j] = pick(keep_q, lq0, w0);
        out_q[1][j] = pick(keep_q, lq1, w1);
        out_q[2][j] = pick(keep_q, lq2, w2);
        out_q[3][j] = pick(keep_q, lq3, w3);
    }
#undef FIELD
}

/* tf2 TransformAccum::accum, lane by lane, of the leg's samples (st_t, st_q) into one side's
 * accumulator. A side's first leg is not accumulated but written into it (accum_side). */
ALWAYS_INLINE void leg_accumulate(block_t *B, int m, double (*vt)[BLOCK], double (*vq)[BLOCK]) {
    for (int j = 0; j < m; j++) {
        double st_t[3] = {B->st_t[0][j], B->st_t[1][j], B->st_t[2][j]};
        double st_q[4] = {B->st_q[0][j], B->st_q[1][j], B->st_q[2][j], B->st_q[3][j]};
        double vec[3] = {vt[0][j], vt[1][j], vt[2][j]};
        double quat[4] = {vq[0][j], vq[1][j], vq[2][j], vq[3][j]};
        accum_leg(st_t, st_q, vec, quat);
        for (int c = 0; c < 3; c++) vt[c][j] = vec[c];
        for (int c = 0; c < 4; c++) vq[c][j] = quat[c];
    }
}

/* TransformAccum::finalize and tf2::Transform's matrix, lane by lane; `end` is a constant. */
ALWAYS_INLINE void block_finalize(block_t *B, int m, int end) {
    for (int j = 0; j < m; j++) {
        double src_t[3] = {B->src_t[0][j], B->src_t[1][j], B->src_t[2][j]};
        double src_q[4] = {B->src_q[0][j], B->src_q[1][j], B->src_q[2][j], B->src_q[3][j]};
        double tgt_t[3] = {B->tgt_t[0][j], B->tgt_t[1][j], B->tgt_t[2][j]};
        double tgt_q[4] = {B->tgt_q[0][j], B->tgt_q[1][j], B->tgt_q[2][j], B->tgt_q[3][j]};
        double rt[3], rq[4], mm[9];
        accum_result(end, src_t, src_q, tgt_t, tgt_q, rt, rq);
        matrix_from_quat(rq, mm);
        for (int c = 0; c < 3; c++) B->rt[c][j] = rt[c];
        for (int c = 0; c < 9; c++) B->m[c][j] = mm[c];
        /* Matrix3x3::getRotation's positive-trace branch; the other lanes are redone below */
        double trace = mm[0] + mm[4] + mm[8];
        double s = sqrt(trace + 1.0);
        double w = s * 0.5;
        s = 0.5 / s;
        B->q[0][j] = (mm[7] - mm[5]) * s;
        B->q[1][j] = (mm[2] - mm[6]) * s;
        B->q[2][j] = (mm[3] - mm[1]) * s;
        B->q[3][j] = w;
        B->trace[j] = trace;
    }
}

/* One block of m <= BLOCK stamps. */
ALWAYS_INLINE void run_block(batch_plan_t *p, const int64_t *stamps, int m, int sorted, block_t *restrict B) {
    /* No accumulator needs clearing: a side's first leg is written into it, and finalize
     * reads only the sides that received a leg (accum_ending). */
    int src_n = 0, tgt_n = 0;
    for (int l = 0; l < p->nlegs; l++) {
        batch_leg_t *L = &p->legs[l];
        int first = L->source_side ? src_n == 0 : tgt_n == 0;
        double (*ot)[BLOCK] = !first ? B->st_t : L->source_side ? B->src_t : B->tgt_t;
        double (*oq)[BLOCK] = !first ? B->st_q : L->source_side ? B->src_q : B->tgt_q;
        if (L->is_static) {
            for (int c = 0; c < 3; c++)
                for (int j = 0; j < m; j++) ot[c][j] = L->st_t[c];
            for (int c = 0; c < 4; c++)
                for (int j = 0; j < m; j++) oq[c][j] = L->st_q[c];
        } else {
            int uniform = sorted ? leg_brackets(L, stamps, m, 1, B) : leg_brackets(L, stamps, m, 0, B);
            /* the sine every bracket of the leg can take (sin_level), as a constant */
            switch (L->sin_level) {
            case SIN_LEVEL_SHORT:
                if (uniform) leg_interpolate(B, L, stamps, m, SIN_LEVEL_SHORT, 1, ot, oq);
                else leg_interpolate(B, L, stamps, m, SIN_LEVEL_SHORT, 0, ot, oq);
                break;
            case SIN_LEVEL_SERIES: leg_interpolate(B, L, stamps, m, SIN_LEVEL_SERIES, 0, ot, oq); break;
            default: leg_interpolate(B, L, stamps, m, SIN_LEVEL_LIBM, 0, ot, oq); break;
            }
        }
        if (!first) {
            if (L->source_side) leg_accumulate(B, m, B->src_t, B->src_q);
            else leg_accumulate(B, m, B->tgt_t, B->tgt_q);
        }
        if (L->source_side) src_n++;
        else tgt_n++;
    }
    switch (accum_ending(p->end, src_n, tgt_n)) {
    case END_IDENTITY: block_finalize(B, m, END_IDENTITY); break;
    case END_TARGET_PARENT_OF_SOURCE: block_finalize(B, m, END_TARGET_PARENT_OF_SOURCE); break;
    case END_SOURCE_PARENT_OF_TARGET: block_finalize(B, m, END_SOURCE_PARENT_OF_TARGET); break;
    default: block_finalize(B, m, END_FULL); break;
    }
}

/* Block after block, each written out as it is done (the loops here are vectorised too). */
VECTOR_CLONES
static void run_blocks(batch_plan_t *p, const int64_t *stamps, size_t n, int sorted, int mode,
                       double *out_t, double *out_q, const double *points, double *out_p) {
    block_t B;
    for (size_t i0 = 0; i0 < n; i0 += BLOCK) {
        int m = n - i0 < BLOCK ? (int)(n - i0) : BLOCK;
        run_block(p, stamps + i0, m, sorted, &B);
        if (mode == 1) {
            const double *pt = points + 3 * i0;
            double *o = out_p + 3 * i0;
            for (int j = 0; j < m; j++) {
                double r[3]; /* points may be out_p: each point is read whole before it is written */
                for (int c = 0; c < 3; c++)
                    r[c] = B.m[3 * c][j] * pt[3 * j] + B.m[3 * c + 1][j] * pt[3 * j + 1] +
                           B.m[3 * c + 2][j] * pt[3 * j + 2] + B.rt[c][j];
                memcpy(o + 3 * j, r, sizeof r);
            }
            continue;
        }
        double *ot = out_t + 3 * i0, *oq = out_q + 4 * i0;
        for (int j = 0; j < m; j++)
            for (int c = 0; c < 3; c++) ot[3 * j + c] = B.rt[c][j];
        for (int j = 0; j < m; j++)
            for (int c = 0; c < 4; c++) oq[4 * j + c] = B.q[c][j];
        /* Matrix3x3::getRotation's other branch, for the lanes that take it */
        for (int j = 0; j < m; j++) {
            if (B.trace[j] > 0.0) continue;
            double mm[9];
            for (int c = 0; c < 9; c++) mm[c] = B.m[c][j];
            quat_from_matrix(mm, oq + 4 * j);
        }
    }
}

void batch_run(batch_plan_t *p, const int64_t *stamps, size_t n, int sorted, int mode, double *out_t,
               double *out_q, const double *points, double *out_p) {
    run_blocks(p, stamps, n, sorted, mode, out_t, out_q, points, out_p);
}
