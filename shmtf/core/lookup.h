/* tf2's lookup algorithm over a mapped segment: per-frame reads, the chain walk, the math. */
#ifndef SHMTF_LOOKUP_H
#define SHMTF_LOOKUP_H

#include "segment.h"

/* Result of a lookup: tf2::Transform, kept both as basis matrix and as quaternion. */
typedef struct {
    double t[3];
    double q[4]; /* x, y, z, w: tf2's Matrix3x3::getRotation of m */
    double m[9]; /* row-major basis */
} xform_t;

/* Status of reading one frame at one time (tf2 TimeCache::getData). */
enum gd_status {
    GD_OK = 0,
    GD_NO_CACHE,      /* frame known only as a parent */
    GD_EMPTY,         /* dynamic cache with no sample (after a clear) */
    GD_EXTRAP_ONLY,   /* one sample, at another time */
    GD_EXTRAP_FUTURE, /* after the newest sample */
    GD_EXTRAP_PAST,   /* before the oldest sample */
    GD_CORRUPT,       /* an index or length in the frame record is out of range */
    GD_CONTENDED,     /* the frame's seqlock stayed busy past the retry bound */
};

/* Walk outcome codes, mapped to exceptions by the module. */
enum walk_code {
    WALK_OK = 0,
    WALK_LOOP,          /* LookupException: the tree contains a loop */
    WALK_CONNECTIVITY,  /* ConnectivityException */
    WALK_EXTRAPOLATION, /* ExtrapolationException */
    WALK_CORRUPT,       /* SegmentCorruptError */
    WALK_CONTENDED,     /* SegmentContendedError */
};

typedef struct {
    int code;
    int gd;          /* for WALK_EXTRAPOLATION: which message (GD_EXTRAP_*, or GD_EMPTY: none) */
    int64_t t0, t1;  /* requested time, buffer time for the message */
    uint32_t frame;  /* id of the frame that was corrupt or contended */
} walk_err_t;

/* Per-frame read cache: the bracket last read for a frame, valid while its seq is unchanged. */
typedef struct {
    uint32_t id;
    int valid;
    uint64_t seq;
    uint32_t kind;
    int has_hi;
    int lo_is_oldest;
    int lo_is_newest; /* valid && !has_hi: lo is the newest sample, reusable for time == its stamp */
    /* frame_latest's answer, valid while seq == latest_seq */
    int latest_valid, latest_status;
    uint64_t latest_seq;
    int64_t latest_stamp;
    uint32_t latest_parent;
    sample_t lo, hi;
    /* slerp constants for (lo, hi) */
    int slerp_same;
    double theta, inv_sin, sign;
    /* the latest path's interpolated sample (memo, at memo_time), valid while seq == memo_seq:
     * a time-0 lookup asks for the same latest common time again until a frame changes */
    int memo_valid;
    int64_t memo_time;
    uint64_t memo_seq;
    sample_t memo;
} cursor_t;

#define SHMTF_NCURSORS 16 /* a power of two */

/*
 * Local transforms (a Buffer's own, from set_transform) live in a second, private segment.
 * A walk over both ("overlay") uses one id space: a shared frame keeps its id, local frame L
 * is SHMTF_LOCAL_BASE + L. A name means the local frame while the local store has a cache
 * for it (it was a child there), else the shared one; parent ids read from either segment are
 * mapped to that canonical id through the tables s2c (shared id -> canonical) and l2c (local
 * id -> canonical), which the module rebuilds when either frame count or the local data set
 * changes. A local cache that is empty (cleared) answers with the shared frame of its name
 * (its "twin", l2s) whenever that one has a cache: the shared frame answers while the Buffer
 * holds no data of its own, and tf2's empty cache answers only when neither has data.
 */
#define SHMTF_LOCAL_BASE (1u << 21) /* above SHMTF_MAX_FRAMES_LIMIT */

typedef struct walk_ctx {
    const seg_t *seg;
    uint32_t frame_count; /* snapshot; re-read when a parent id is newer */
    cursor_t cur[SHMTF_NCURSORS];
    /* overlay: NULL for a walk over one segment (then ids are that segment's) */
    struct walk_ctx *ov;           /* the local segment's context */
    const uint32_t *s2c, *l2c;     /* canonical ids, indexed by raw id (0 unused) */
    const uint32_t *l2s;           /* local id -> shared id of the same name (0: none); l2c_n long */
    uint32_t s2c_n, l2c_n;         /* table lengths; a raw id past them maps to itself */
    /* how long a frame the writer holds (odd seq) is waited out before the walk gives up with
     * WALK_CONTENDED: 0 is SHMTF_CONTENDED_NS; a binding that holds a lock other threads need
     * (Python's GIL) sets it short and waits between walks without the lock */
    int64_t contended_ns;
} walk_ctx_t;

/* The canonical id of a raw parent id read from the shared (local = 0) or local segment. */
static inline uint32_t walk_canon(const walk_ctx_t *ctx, int local, uint32_t raw) {
    if (raw == 0) return 0;
    if (local) return raw < ctx->l2c_n ? ctx->l2c[raw] : SHMTF_LOCAL_BASE + raw;
    return raw < ctx->s2c_n ? ctx->s2c[raw] : raw;
}

/* Waiting out a frame the writer holds (lookup.c): spin, then sleep-poll up to limit_ns
 * (0: SHMTF_CONTENDED_NS). */
typedef struct {
    uint32_t spins;
    int64_t deadline;
    int64_t limit_ns;
} backoff_t;
/* Returns 0 to try again, -1 when the frame has been busy for too long. */
int seg_backoff(backoff_t *b);

/* A parent id read from a sample names a published frame (re-reading the frame count if needed). */
int walk_parent_ok(walk_ctx_t *ctx, uint32_t parent);

void walk_ctx_init(walk_ctx_t *ctx, const seg_t *seg);
/* Re-read the frame count before reusing a context for a new lookup; cursors stay. */
void walk_ctx_refresh(walk_ctx_t *ctx);

/* tf2 BufferCore::lookupTransformImpl for compact ids (frame index + 1). */
int shmtf_lookup(walk_ctx_t *ctx, uint32_t target, uint32_t source, int64_t time, xform_t *out,
                 int64_t *time_out, walk_err_t *err);

/* tf2 BufferCore::getLatestCommonTime (target == source: that frame's latest stamp, 0 if none). */
int shmtf_latest_common_time(walk_ctx_t *ctx, uint32_t target, uint32_t source, int64_t *time, walk_err_t *err);

/* tf2 TimeCache::getLatestTimeAndParent; returns GD_OK, GD_NO_CACHE, GD_CORRUPT or GD_CONTENDED. */
int frame_latest(walk_ctx_t *ctx, uint32_t id, int64_t *stamp, uint32_t *parent);
/* frame_latest for a canonical id of an overlay walk (or a plain one): the parent is canonical. */
int walk_latest(walk_ctx_t *ctx, uint32_t id, int64_t *stamp, uint32_t *parent);

/* A consistent copy of a frame record's bookkeeping, for inspection. */
typedef struct {
    uint32_t kind, count, auth_len;
    uint64_t inserts, last_insert_ns;
    sample_t newest, oldest;
    char authority[SHMTF_AUTHORITY_CAPACITY];
    /* format v2: the authority before the last change, and how many changes there were */
    uint32_t other_auth_len;
    uint64_t auth_changes;
    char other_authority[SHMTF_AUTHORITY_CAPACITY];
} frame_info_t;
int frame_read_info(const seg_t *seg, uint32_t id, frame_info_t *info);
/* Copy a frame's samples (oldest first); returns the count, or -GD_CORRUPT / -GD_CONTENDED. */
int frame_read_samples(const seg_t *seg, uint32_t id, sample_t *out, uint32_t cap);

/* The math, exactly as tf2 does it. */
void xform_identity(xform_t *x);
void xform_from_tq(xform_t *x, const double t[3], const double q[4]);
void xform_compose(const xform_t *a, const xform_t *b, xform_t *out); /* a * b */
void xform_apply(const xform_t *x, const double p[3], double out[3]);

#endif
