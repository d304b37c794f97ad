/*
 * The overlay: a Buffer's own (local) frames answered together with the shared segment's in
 * one walk (lookup.h's contract: one id space, shared frame S keeps its id, local frame L is
 * SHMTF_LOCAL_BASE + L, parents mapped through s2c / l2c, an emptied local cache giving way to
 * its shared twin through l2s).
 *
 * A Buffer's local transforms live in a private segment that only its process writes. A frame
 * name means the local frame while the local store has a cache for it (it was a child there),
 * else the shared frame of that name; an emptied local cache answers with the shared frame of
 * its name when that one has a cache (walk_get), so the shared frame answers whenever the
 * Buffer holds no data of its own, and tf2's empty cache when neither does. The shared segment
 * is only read.
 *
 * Frame order (allFramesAsString, loop messages, frame lists) is the order in which the Buffer
 * learned of each frame, as tf2's ids are the order it first heard of each: the shared frames
 * in their id order, and each local frame after the shared frames there were when it was
 * allocated (ov_born_t), local frames among themselves in their id order. A name known in both
 * takes the earlier place. Local frames allocated before the current shared segment was linked
 * (no writer yet, or a writer restart) come first.
 *
 * The tables are rebuilt (ov_rebuild) when either segment's frame count or the local data set
 * (gen, bumped by the owner: a frame's first sample, a clear) changes. Not thread-safe: the
 * owner serialises every use (Python: the GIL).
 */
#ifndef SHMTF_OVERLAY_H
#define SHMTF_OVERLAY_H

#include <stdint.h>

#include "lookup.h"
#include "names.h"
#include "text.h"

/* When each local frame was allocated: at[L] is how many shared frames there were then. */
typedef struct {
    uint32_t *at; /* local max_frames + 1 entries, allocated on first use */
    uint32_t n;   /* local frames noted */
} ov_born_t;

typedef struct {
    const seg_t *shared, *local;
    const shmtf_names_t *shared_names, *local_names; /* kept current by the owner */
    uint32_t *s2c, *l2c;       /* canonical ids by raw id, max_frames + 1 entries each */
    uint32_t *s2l, *l2s;       /* the other segment's id of the same name (0: none), as long */
    uint32_t seen_shared, seen_local; /* the frame counts the tables are for */
    uint64_t gen, seen_gen;    /* local data-set changes, and the one the tables are for */
} ov_t;

/* Tables for these two segments and their name tables (borrowed, kept current by the caller);
 * the first ov_sync builds them. SHMTF_OK or SHMTF_E_NO_MEMORY. */
int ov_init(ov_t *ov, const seg_t *shared, const shmtf_names_t *shared_names, const seg_t *local,
            const shmtf_names_t *local_names);
void ov_free(ov_t *ov);

/* Whether the tables are out of date: a frame count moved, or gen did. */
int ov_stale(const ov_t *ov);
/* Rebuild the tables from the name tables as they are now (refresh them first). Returns GD_OK,
 * or the GD_ code of a local frame that could not be read, *bad its canonical id. */
int ov_rebuild(ov_t *ov, uint32_t *bad);

/* Make `ctx` (over the shared segment) and `lctx` (over the local one) one overlay walk. */
void ov_bind(const ov_t *ov, walk_ctx_t *ctx, walk_ctx_t *lctx);

/* The canonical id of local frame L / shared frame S (raw ids of their name tables). */
static inline uint32_t ov_canon_local(const ov_t *ov, uint32_t L) {
    return L <= ov->seen_local ? ov->l2c[L] : SHMTF_LOCAL_BASE + L;
}
static inline uint32_t ov_canon_shared(const ov_t *ov, uint32_t S) {
    return S <= ov->seen_shared ? ov->s2c[S] : S;
}
/* The canonical id of a name (0: neither table holds it). */
uint32_t ov_find(const ov_t *ov, const char *name, size_t len);
/* The name of a canonical id ("?" when its table does not hold it yet). */
const char *ov_name(const ov_t *ov, uint32_t id, size_t *len);
/* Shared frames there are now (clamped to max_frames). */
uint32_t ov_shared_count(const ov_t *ov);

/* Note `shared_count` as the birth of every local frame allocated since the last call.
 * SHMTF_OK or SHMTF_E_NO_MEMORY. */
int ov_born_note(ov_born_t *born, const seg_t *local, uint32_t shared_count);
void ov_born_free(ov_born_t *born);

/* Every frame of the walk, once, by canonical id, in the Buffer's order: a malloc'd array of
 * *n ids (NULL when out of memory). */
uint32_t *ov_order(const ov_t *ov, const ov_born_t *born, uint32_t *n);

/* tf2 allFramesAsString over both segments, in the Buffer's order (tables current). */
int ov_all_frames_as_string(const ov_t *ov, const ov_born_t *born, strbuf_t *out);

#endif
