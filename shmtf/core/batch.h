/*
 * Batch lookups: one frame pair at many stamps, with tf2's walk done once per batch.
 *
 * For the common case (every frame on the chain keeps one parent over the batch's time
 * span, and every stamp lies inside every dynamic frame's cache) the walk has the same
 * shape at every stamp. batch_plan checks that case and copies each frame's samples over
 * the span out of the segment under its seqlock; batch_run then interpolates and composes
 * the chain for blocks of stamps at a time, vectorised where the CPU allows.
 *
 * Results are bit for bit those of shmtf_lookup at each stamp (same operations, same
 * order, no FMA contraction). When the case does not hold, batch_plan says so and the
 * caller does one shmtf_lookup per stamp, which raises tf2's error for the first stamp
 * that fails.
 */
#ifndef SHMTF_BATCH_H
#define SHMTF_BATCH_H

#include <stddef.h>

#include "lookup.h"

#define BATCH_MAX_LEGS 32  /* longer chains take the per-stamp path */
#define BATCH_MIN_STAMPS 8 /* fewer stamps take the per-stamp path */

/* A bracket's record: what interpolating inside it reads, in 16 doubles (two cache lines),
 * so that a lane loads four vectors and a block of lanes transposes them. */
enum {
    R_T_LO = 0,     /* 3: the older sample's translation */
    R_INV_SIN = 3,  /* 1 / sin(theta), 0 if theta is 0 */
    R_T_HI = 4,     /* 3: the newer sample's translation */
    R_THETA = 7,    /* half the slerp angle */
    R_Q_LO = 8,     /* 4: the older sample's rotation */
    R_Q_HI = 12,    /* 4: the newer sample's rotation, times the slerp's sign (exact: +-1) */
    R_SIZE = 16
};

/* One frame on the chain: its sample (static) or its samples over the batch's span as one
 * record per bracket (k, k + 1), so that the kernel's loop over stamps loads a lane's
 * bracket as four short vectors. */
typedef struct {
    int source_side; /* accumulated into the source side (1) or the target side (0) */
    int is_static;
    double st_t[3], st_q[4];  /* the static sample */
    uint32_t n;               /* dynamic: samples copied, n >= 2 */
    int oldest_in, newest_in; /* the copy begins at the frame's oldest / ends at its newest */
    int oldest_shared;        /* oldest_in, and samples 0 and 1 share a stamp: a lookup at that
                               * stamp takes sample 0 (tf2 findClosest), not the bracket search's */
    double inv_step;          /* (n - 1) / (stamp[n - 1] - stamp[0]): where a stamp should fall */
    uint32_t cap;
    void *mem;
    int64_t *stamp;           /* n + 1, the last one INT64_MAX */
    double *den;              /* n: bracket k = (k, k + 1); den[k] = stamp[k + 1] - stamp[k] */
    double *rec;              /* n records of R_SIZE, 64-byte aligned; bracket n - 1 is the
                               * newest sample on both sides */
    unsigned char *ready;     /* n: the record's slerp constants and sign are in */
    int all_ready;            /* every bracket's constants were worked out by the plan */
    int sin_level;            /* tfmath.h's sin_level of the widest ready bracket */
    uint32_t k;               /* search cursor, kept across stamps */
} batch_leg_t;

typedef struct {
    int end; /* enum walk_ending */
    int nlegs;
    batch_leg_t legs[BATCH_MAX_LEGS + 1];
} batch_plan_t;

void batch_plan_init(batch_plan_t *p);
void batch_plan_free(batch_plan_t *p);
/* Free the buffers of a plan kept for reuse if they hold more than max_bytes. */
void batch_plan_trim(batch_plan_t *p, size_t max_bytes);
#define BATCH_KEEP_BYTES ((size_t)16 << 20)

/* The span of n >= 1 stamps, and whether they never decrease; returns whether one is 0. */
int batch_scan(const int64_t *stamps, size_t n, int64_t *tmin, int64_t *tmax, int *sorted);

/*
 * Plan the lookup of source in target for stamps in [tmin, tmax] (no stamp 0). Returns 1
 * when the batch path applies, 0 when the caller must look each stamp up alone.
 * `nstamps` bounds how much copying is worth it.
 */
int batch_plan(walk_ctx_t *ctx, uint32_t target, uint32_t source, int64_t tmin, int64_t tmax,
               size_t nstamps, batch_plan_t *p);

/*
 * Answer `n` stamps with a plan. Mode 0 writes out_t (n, 3) and out_q (n, 4); mode 1 maps
 * points (n, 3) into out_p (n, 3). `sorted`: stamps never decrease (a sweep).
 */
void batch_run(batch_plan_t *p, const int64_t *stamps, size_t n, int sorted, int mode, double *out_t,
               double *out_q, const double *points, double *out_p);

#endif
