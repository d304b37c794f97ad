/*
 * Lookups by frame id, as every binding answers them: tf2's identity rule, the full lookup's
 * two legs, canTransform's walk and batches with the batch kernel and its per-stamp fallback.
 * The Python module and the public C API (api.c) both call these, so their answers are the
 * same bit for bit. Names and their checks stay with the bindings (text.h has the messages).
 */
#ifndef SHMTF_QUERY_H
#define SHMTF_QUERY_H

#include <stdatomic.h>
#include <stddef.h>

#include "batch.h"
#include "lookup.h"
#include "names.h"
#include "text.h"

/* The stamp tf2 gives an identity lookup (target == source) of frame `id` (0: a frame the
 * segment does not know) at `time`: the time itself, or at time 0 the frame's latest. */
int64_t q_identity_time(walk_ctx_t *ctx, uint32_t id, int64_t time);

/* A failed leg: the walk error and the pair of frames it was between. */
typedef struct {
    walk_err_t err;
    uint32_t target, source;
} q_err_t;

/*
 * tf2 lookupTransform(target, target_time, source, source_time, fixed): source at source_time
 * into fixed, then fixed into target at target_time, composed. source_is_fixed /
 * target_is_fixed: the names are equal (that leg is tf2's identity). Returns WALK_OK or the
 * failing leg's code with *e filled.
 */
int q_lookup_full(walk_ctx_t *ctx, uint32_t tid, int64_t tt, uint32_t sid, int64_t st, uint32_t fid,
                  int source_is_fixed, int target_is_fixed, xform_t *out, int64_t *stamp, q_err_t *e);

/*
 * A batch: `identity` (target and source are one name) or ids tid, sid; ns stamps; mode 0
 * writes n = ns translations (oa, n x 3) and rotations (ob, n x 4); mode 1 maps n points
 * (oa, n x 3) into ob (n x 3), at stamps[i] or, with ns == 1, all at stamps[0].
 * *plan / *plan_busy: a plan kept across calls by its owner, taken by one thread at a time
 * (another thread meanwhile uses a plan of its own). Safe to call without the caller's locks.
 * `ctx` is the caller's walk context (a plain one, or one with a Buffer's overlay).
 * Returns -1 when every stamp was answered, or the index of the first stamp that failed
 * (*err says why). *out_of_range: the index of the first stamp a ROS time cannot carry
 * (timerange.h; nothing after it answered), else -1. *batched: whether the batch kernel answered.
 */
ptrdiff_t q_many(walk_ctx_t *ctx, batch_plan_t **plan, atomic_int *plan_busy, int identity,
                 uint32_t tid, uint32_t sid, const int64_t *stamps, size_t ns, size_t n, int mode,
                 double *oa, double *ob, walk_err_t *err, int *batched, ptrdiff_t *out_of_range);

/* One frame's bookkeeping for the frame lists (shmtf_frames, Reader.frames): frame_read_info
 * with its failures, and an authority that is not UTF-8, as errors (status returned, message
 * in err); the parent's name is brought into the table. */
int q_frame_info(const seg_t *seg, shmtf_names_t *names, uint32_t id, frame_info_t *fi, strbuf_t *err);

/* Free a plan kept by q_many. */
void q_plan_free(batch_plan_t **plan);

#endif
