/*
 * shmtf.h: the public C11 API of shmtf, a shared-memory transform cache for ROS 2.
 *
 * One writer per host (shmtf-writer) stores /tf and /tf_static in a POSIX shared-memory
 * segment; every process attaches to it read-only and answers tf2 lookups itself, with
 * tf2's rules and tf2's error messages. This library is the only code that reads the
 * segment, for C, C++ and Python alike, so every language gets the same answers bit for bit.
 *
 * Conventions
 *   - Times are int64 nanoseconds (ROS time: builtin_interfaces/Time as sec * 1e9 + nanosec).
 *     Time 0 asks for the latest common time, as in tf2.
 *   - A transform from `source` into `target` maps points given in the source frame into the
 *     target frame (tf2's lookupTransform(target, source, time)). Quaternions are x, y, z, w.
 *   - Every function returns SHMTF_OK (0) or a status code; after a failure,
 *     shmtf_last_error() gives the message (tf2's exact text for tf2's errors).
 *   - A shmtf_reader is used by one thread at a time (give each thread its own, or hold a
 *     lock); different readers, in one process or many, never disturb each other or the writer.
 *   - When the writer restarts it replaces the segment; a reader re-attaches by itself on its
 *     next call.
 *
 * docs/c-api.md is the reference with a worked example; docs/format.md specifies the segment.
 */
#ifndef SHMTF_H
#define SHMTF_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(SHMTF_BUILDING_LIBRARY) && defined(__GNUC__)
#define SHMTF_API __attribute__((visibility("default")))
#else
#define SHMTF_API
#endif

#define SHMTF_API_VERSION 1 /* bumped when this header changes incompatibly */

/* ---- status codes ---- */
typedef enum shmtf_status {
    SHMTF_OK = 0,
    /* tf2's exceptions (tf2/exceptions.h), with tf2's messages */
    SHMTF_E_LOOKUP = 1,           /* tf2::LookupException: unknown frame, loop in the tree */
    SHMTF_E_CONNECTIVITY = 2,     /* tf2::ConnectivityException: frames in different trees */
    SHMTF_E_EXTRAPOLATION = 3,    /* tf2::ExtrapolationException: time outside the cache */
    SHMTF_E_INVALID_ARGUMENT = 4, /* tf2::InvalidArgumentException: empty or "/..." frame id */
    SHMTF_E_TIMEOUT = 5,          /* tf2::TimeoutException (waiting wrappers, e.g. C++) */
    /* the segment */
    SHMTF_E_NOT_FOUND = 10,  /* no segment of that name: the writer is not running */
    SHMTF_E_STARTING = 11,   /* the writer is still creating the segment */
    SHMTF_E_VERSION = 12,    /* the segment has another format version */
    SHMTF_E_CORRUPT = 13,    /* not a valid segment, or an index in it is out of range */
    SHMTF_E_CONTENDED = 14,  /* a frame stayed locked: the writer died in mid-write */
    SHMTF_E_SUPERSEDED = 15, /* replaced by a newer writer, and re-attaching failed */
    /* the call */
    SHMTF_E_USAGE = 20,     /* a NULL pointer, a bad size or segment name */
    SHMTF_E_NO_MEMORY = 21,
    SHMTF_E_SYSTEM = 22, /* a system call failed (the message has errno's text) */
} shmtf_status;

/* The enumerator's name without "SHMTF_", e.g. "E_LOOKUP"; "unknown" for other values. */
SHMTF_API const char *shmtf_status_name(int status);
/* tf2's exception class name for a tf2 status ("LookupException", ...), else NULL. */
SHMTF_API const char *shmtf_exception_name(int status);
/* The message of the last call on this thread that failed; "" if none. Valid until this
 * thread's next shmtf call. */
SHMTF_API const char *shmtf_last_error(void);

/* ---- versions ---- */
SHMTF_API const char *shmtf_version(void); /* the package version, e.g. "0.2.0" */
SHMTF_API int shmtf_format_version(void);  /* the segment format version this library reads */

/* ---- attaching ---- */
typedef struct shmtf_reader shmtf_reader;

/* The longest segment name, in bytes after its one leading '/': one path component (POSIX shm
 * names live in one directory, whose entries are at most 255 bytes); shmtf.naming uses it too. */
#define SHMTF_SEGMENT_NAME_MAX 250

/* The default segment name: $SHMTF_SEGMENT if set, else "/shmtf_domain_<ROS_DOMAIN_ID>"
 * (domain 0 when unset), as shmtf.naming in Python. Writes a NUL-terminated name. */
SHMTF_API int shmtf_default_segment_name(char *buf, size_t size);

/* Map segment `name` (NULL: the default) read-only. On success *out is a new reader. */
SHMTF_API int shmtf_attach(const char *name, shmtf_reader **out);
/* Unmap and free (NULL is fine). */
SHMTF_API void shmtf_detach(shmtf_reader *r);
/* The name this reader attached to, e.g. "/shmtf_domain_0". */
SHMTF_API const char *shmtf_segment_name(const shmtf_reader *r);

/* ---- lookups ---- */
typedef struct shmtf_transform {
    double translation[3]; /* x, y, z in metres */
    double rotation[4];    /* unit quaternion x, y, z, w */
    int64_t stamp_ns;      /* tf2's stamp of the result */
} shmtf_transform;

/* tf2 lookupTransform(target, source, time): the transform mapping points in source_frame
 * into target_frame at time_ns (0: latest common time). */
SHMTF_API int shmtf_lookup_transform(shmtf_reader *r, const char *target_frame, const char *source_frame,
                           int64_t time_ns, shmtf_transform *out);

/* tf2 lookupTransform(target, target_time, source, source_time, fixed_frame): source at
 * source_time into fixed_frame, then fixed_frame into target at target_time. */
SHMTF_API int shmtf_lookup_transform_full(shmtf_reader *r, const char *target_frame, int64_t target_time_ns,
                      const char *source_frame, int64_t source_time_ns, const char *fixed_frame,
                      shmtf_transform *out);

/* tf2 canTransform: SHMTF_OK if the lookup would succeed; otherwise the status the lookup
 * would fail with, and shmtf_last_error() is tf2's error string for canTransform (which
 * words frame id errors as "Invalid frame ID ..."). */
SHMTF_API int shmtf_can_transform(shmtf_reader *r, const char *target_frame, const char *source_frame,
                        int64_t time_ns);
SHMTF_API int shmtf_can_transform_full(shmtf_reader *r, const char *target_frame, int64_t target_time_ns,
                             const char *source_frame, int64_t source_time_ns,
                             const char *fixed_frame);

/* ---- batches, into caller-owned arrays ---- */

/* One frame pair at n stamps: translations[3 * i .. 3 * i + 2] and rotations[4 * i ..] get the
 * lookup at stamps_ns[i], bit for bit what shmtf_lookup_transform gives. On an error nothing useful is in
 * the arrays and the error is the first failing stamp's. */
SHMTF_API int shmtf_lookup_many(shmtf_reader *r, const char *target_frame, const char *source_frame,
                      const int64_t *stamps_ns, size_t n, double *translations, double *rotations);

/* Map n points (x, y, z at points[3 * i ..]) from source_frame into target_frame, point i at
 * stamps_ns[i] (n_stamps == n, a stamp per point: deskew) or all at stamps_ns[0]
 * (n_stamps == 1). out may be points itself. */
SHMTF_API int shmtf_transform_points(shmtf_reader *r, const char *target_frame, const char *source_frame,
                           const int64_t *stamps_ns, size_t n_stamps, const double *points,
                           size_t n, double *out);

/* ---- the tree ---- */
enum shmtf_frame_kind {
    SHMTF_FRAME_NONE = 0,    /* known only as a parent */
    SHMTF_FRAME_DYNAMIC = 1, /* from /tf: a time cache */
    SHMTF_FRAME_STATIC = 2,  /* from /tf_static: one timeless sample */
};

typedef struct shmtf_frame_info {
    const char *name;   /* valid until the reader's next call or shmtf_detach */
    const char *parent; /* parent of the newest sample; NULL when it has none */
    int kind;           /* enum shmtf_frame_kind */
    uint32_t count;     /* samples held */
    int64_t newest_ns, oldest_ns;
    char authority[65]; /* the node that published the newest sample */
    uint64_t inserts;   /* samples ever stored */
} shmtf_frame_info;

/* Number of frames (ids 1..n, in tf2's id order). */
SHMTF_API int shmtf_frame_count(shmtf_reader *r, size_t *n);
/* Fill frames[0 .. min(cap, count)); *n gets the count (call with cap 0 to size an array). */
SHMTF_API int shmtf_frames(shmtf_reader *r, shmtf_frame_info *frames, size_t cap, size_t *n);

/* tf2 allFramesAsString / allFramesAsYAML, byte for byte. *text is malloc'ed, NUL-terminated;
 * free it with shmtf_free. */
SHMTF_API int shmtf_all_frames_as_string(shmtf_reader *r, char **text);
SHMTF_API int shmtf_all_frames_as_yaml(shmtf_reader *r, char **text);
SHMTF_API void shmtf_free(void *p);

/* tf2's time text (displayTimePoint, "%.6f" seconds): what every message and dump prints. */
#define SHMTF_TIME_TEXT_SIZE 48
SHMTF_API int shmtf_format_time(int64_t ns, char buf[SHMTF_TIME_TEXT_SIZE]);

/* ---- the writer ---- */
/* A writer whose heartbeat is older than this (it beats at 20 Hz) is stale: crashed or hung. */
#define SHMTF_WRITER_STALE_NS 1000000000LL

typedef enum shmtf_writer_state {
    SHMTF_WRITER_ALIVE = 0,      /* open, heartbeat fresh */
    SHMTF_WRITER_STALE = 1,      /* open, no heartbeat for SHMTF_WRITER_STALE_NS: crashed or hung */
    SHMTF_WRITER_CLOSED = 2,     /* shut down cleanly; the data is its last */
    SHMTF_WRITER_SUPERSEDED = 3, /* a newer writer replaced this segment */
    SHMTF_WRITER_STARTING = 4,   /* still formatting the segment */
} shmtf_writer_state;

typedef struct shmtf_writer_status {
    int state;               /* enum shmtf_writer_state */
    uint32_t pid;            /* the writer's process id */
    double heartbeat_age_s;  /* since its last heartbeat (it beats at 20 Hz) */
    int64_t writer_time_ns;  /* the writer's ROS time at that heartbeat */
    uint32_t clock_kind;     /* 0 system time, 1 simulated (/clock) */
    uint64_t incarnation;    /* changes with every writer start */
    uint32_t frame_count;
    uint64_t stored, overwritten, clears, messages, rejected;
} shmtf_writer_status;

SHMTF_API int shmtf_get_writer_status(shmtf_reader *r, shmtf_writer_status *out);
/* "alive", "stale", "closed", "superseded", "starting" */
SHMTF_API const char *shmtf_writer_state_name(int state);

/* ---- waiting for new data ----
 * A lookup with a timeout tries, and while it fails sleeps on the segment's notify word (which
 * the writer bumps after every change, FUTEX_WAKE), as Python's Buffer does: it wakes within
 * microseconds of a store and uses no CPU meanwhile. The timeout runs on the writer's ROS time:
 * its sim clock while it follows /clock and is alive (a paused simulation pauses the timeout),
 * CLOCK_MONOTONIC otherwise. shmtf_wait_for_transform is the whole loop for one reader; the
 * pieces below are for a caller that shares a reader between threads (shmtf::Buffer). */

/* Wait up to timeout_ns (on the writer's time) until canTransform(target, source, time) holds;
 * returns its status then: SHMTF_OK, or the last failure (tf2's error in shmtf_last_error()).
 * timeout_ns <= 0: one try, as shmtf_can_transform. */
SHMTF_API int shmtf_wait_for_transform(shmtf_reader *r, const char *target, const char *source, int64_t time,
                                       int64_t timeout_ns);

/* A waiter: its own read-only mapping of the header of r's segment, so that it may sleep while
 * other threads use r (or r is re-attached to a new writer's segment). Open it under the
 * caller's lock of r; use it without. */
typedef struct shmtf_waiter shmtf_waiter;
SHMTF_API int shmtf_waiter_open(const shmtf_reader *r, shmtf_waiter **out);
SHMTF_API void shmtf_waiter_close(shmtf_waiter *w); /* NULL is fine */
/* The notify word now (0 for NULL): read it before the attempt it is to wake. */
SHMTF_API uint32_t shmtf_waiter_word(const shmtf_waiter *w);
/* Whether w's segment was replaced by a newer writer's (open a new waiter then). */
SHMTF_API int shmtf_waiter_superseded(const shmtf_waiter *w);

/* A timeout on the writer's time (fields private; set by shmtf_deadline_start). */
typedef struct shmtf_deadline {
    int64_t timeout_ns, elapsed_ns, mono_ns, sim_ns;
    int on_sim;
} shmtf_deadline;
SHMTF_API void shmtf_deadline_start(shmtf_deadline *d, int64_t timeout_ns);
/* Account for the time since the last call, on w's writer clock (w NULL: CLOCK_MONOTONIC);
 * nonzero once the timeout has passed. */
SHMTF_API int shmtf_deadline_expired(shmtf_deadline *d, const shmtf_waiter *w);
/* Sleep until w's notify word differs from `last`, or what is left of d passes (at most 50 ms,
 * after which the caller checks again); w NULL (no segment yet): 1 ms. 0 woken, 1 timed out. */
SHMTF_API int shmtf_wait(const shmtf_waiter *w, uint32_t last, const shmtf_deadline *d);

#ifdef __cplusplus
}
#endif

#endif
