/* The writing side: creating a segment and inserting transforms with tf2's rules. */
#ifndef SHMTF_STORE_H
#define SHMTF_STORE_H

#include "segment.h"

typedef struct {
    seg_t seg;
    uint32_t *hash; /* open addressing: frame id (index + 1), 0 = empty */
    uint32_t hash_mask;
    uint32_t frame_count;
} store_t;

typedef struct {
    const char *parent;
    size_t parent_len;
    const char *child;
    size_t child_len;
    int64_t stamp;
    double t[3];
    double q[4];
} tf_in_t;

/* Lay out a fresh header in `base` (zeroed memory of `size` bytes). Returns NULL or an error text. */
const char *store_format(uint8_t *base, uint64_t size, uint32_t max_frames, uint32_t ring_capacity,
                         uint32_t name_capacity, int64_t cache_time_ns, uint64_t incarnation,
                         uint32_t pid, uint64_t created_ns);

/* Attach the writer to a segment formatted by store_format; rebuilds the name index. */
const char *store_open(store_t *st, uint8_t *base, uint64_t size);
void store_release(store_t *st);

/*
 * tf2 BufferCore::setTransform for one transform. Returns R_STORED or the
 * (first) reason it was not stored. `all_reasons` (may be NULL) receives a
 * bitmask of every tf2 validation error found, as tf2 logs each of them.
 */
int store_set(store_t *st, const tf_in_t *in, int is_static, const char *authority, size_t auth_len,
              uint64_t now_ns, uint32_t *all_reasons);

/* tf2 BufferCore::clear: drop every dynamic frame's samples; static frames keep theirs. */
void store_clear(store_t *st);
/* The rotation tf2 stores, checks and prints for q_in (x, y, z, w): Matrix3x3::getRotation of
 * setRotation's matrix (store.c says what that does to zero, NaN and huge quaternions). */
void store_rotation_read_back(const double q_in[4], double q_out[4]);

void store_count(store_t *st, int reason);

/* Look up a frame id by name without inserting (0 if unknown). */
uint32_t store_find(const store_t *st, const char *name, size_t len);

/* Parse a serialized tf2_msgs/msg/TFMessage (CDR with its 4-byte encapsulation header).
 * On success returns the number of transforms and sets *out (malloc'ed; caller frees);
 * on a malformed buffer returns -1 and sets *why. */
long cdr_parse_tfmessage(const uint8_t *buf, size_t len, tf_in_t **out, const char **why);

/* ---- bulk load (shmtf.bag: shmtf/core/bagload.c) ---- */

/* store_set's judgement of one transform, with no segment: `out` is the transform as stored
 * (rotation read back as tf2 does, one leading '/' stripped from each name); returns R_STORED or
 * the first reason store_set would refuse it for, short of the frame capacity (the caller's).
 * `check_utf8` 0: the caller knows both names (stripped) passed this check before. */
int store_check(const tf_in_t *in, tf_in_t *out, uint32_t name_capacity, uint32_t *all_reasons,
                int check_utf8);

/* Append frame `name` (new to the segment) with its whole history: kind (KIND_*), the samples
 * oldest first (at most one for a static frame, ring_capacity for a dynamic one; `v` NULL: the
 * n samples are in its slots already, from store_load_samples), the authority
 * (NULL: none, the frame never stored), its insert count. One seqlock section. Returns the frame
 * id, or 0 (nothing written) if the name is known, too long, or the segment is full. */
uint32_t store_load_frame(store_t *st, const char *name, size_t len, uint32_t kind, const sample_t *v,
                          uint32_t n, const char *authority, size_t auth_len, uint64_t inserts,
                          uint64_t now_ns);

/* Write n samples into the slots of frame `id` before it is published (id > frame_count, so no
 * reader looks at them yet): loads write frames' samples in parallel, then publish each frame
 * with store_load_frame(..., NULL, n, ...). Returns 0, or -1 (nothing written) out of range. */
int store_load_samples(const store_t *st, uint32_t id, const sample_t *v, uint32_t n);

/* Add a load's totals to the header's counters (messages, stored, overwritten, rejected[reason]). */
void store_load_counts(store_t *st, uint64_t messages, uint64_t stored, uint64_t overwritten,
                       const uint64_t rejected[SHMTF_N_REASONS]);

/* tf2's TransformStorage::operator== (the exact copy insert drops), for the bulk load. */
int store_sample_equal(const sample_t *a, const sample_t *b);

#endif
