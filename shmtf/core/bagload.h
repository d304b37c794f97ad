/*
 * The bulk load of a recording (shmtf.bag): one pass over its TFMessages builds every frame's
 * whole history in process memory with tf2's insert rules; the segment, sized from what that
 * pass found, is then written once, one seqlock section per frame (docs/bags.md).
 */
#ifndef SHMTF_BAGLOAD_H
#define SHMTF_BAGLOAD_H

#include <stddef.h>
#include <stdint.h>

#include "store.h"

#define BL_SLOTS 64 /* positions in a message whose names are remembered */

/* A name of the recording and, once it is a frame, its history. */
typedef struct {
    char *name; /* one leading '/' stripped */
    size_t len;
    uint32_t id;   /* frame id in the order store_set would number it; 0: not a frame */
    uint32_t kind; /* KIND_* */
    sample_t *v;   /* the history, oldest first: v[head .. head + count) */
    uint32_t head, count, cap;
    uint64_t inserts; /* transforms stored (exact copies not) */
    int authored;     /* stored or dropped as an exact copy at least once: tf2 records the authority */
} bl_frame_t;

/* The first refusal of one reason, for the log. */
typedef struct {
    uint64_t count;
    uint32_t all_reasons;
    char *child, *parent;
    size_t child_len, parent_len;
} bl_refusal_t;

typedef struct {
    bl_frame_t *names;
    uint32_t n_names, cap_names;
    uint32_t *slots; /* open addressing: index into names + 1; 0 = empty */
    uint32_t slots_mask;
    uint32_t *order; /* order[id - 1]: index into names of frame id */
    uint32_t n_frames, cap_order;
    int64_t cache_ns; /* tf2's cache time; INT64_MAX: keep everything */
    uint32_t ring_limit;
    uint64_t messages, malformed, transforms, stored, overwritten;
    uint64_t rejected[SHMTF_N_REASONS];
    bl_refusal_t first[SHMTF_N_REASONS];
    int64_t min_stamp, max_stamp; /* over every parsed transform, as the segment's sizing needs */
    uint32_t ring_needed;         /* the largest history any frame reached */
    uint32_t largest;             /* index into names of a frame that reached it (if any) */
    size_t max_name;              /* the longest frame name */
    /* The frames the transform at each position of the last message named (index into names + 1;
     * 0 none): a recording's messages mostly repeat their names in the same order, so a name
     * equal to its slot's is found with one compare, and it was judged valid when numbered. */
    uint32_t slot_child[BL_SLOTS], slot_parent[BL_SLOTS];
} bagload_t;

/* Returns 0, or -1 out of memory. `cache_ns` <= 0: keep everything. */
int bl_init(bagload_t *bl, int64_t cache_ns);
void bl_free(bagload_t *bl);

/* Parse one serialized TFMessage and apply each transform. Returns the transform count, -1 for a
 * malformed message (counted as TF_MALFORMED_MESSAGE; *why says why), -2 out of memory. */
long bl_add(bagload_t *bl, const uint8_t *buf, size_t len, int is_static, const char **why);
/* A message refused whole before parsing (a ROS 1 message that does not convert). */
void bl_refuse_message(bagload_t *bl);

/* Write every frame and the counters into `st`, a freshly created segment whose capacities hold
 * n_frames frames, ring_needed samples and max_name bytes. Returns NULL or what went wrong. */
const char *bl_write(bagload_t *bl, store_t *st, const char *authority, size_t auth_len, uint64_t now_ns);

#endif
