/*
 * The shmtf segment: binary layout, atomic accessors and the seqlock.
 *
 * docs/format.md is the normative description; this header must agree with it.
 * All multi-byte fields are little-endian; the segment is only ever mapped by
 * processes on the same host, and hosts that are not little-endian are refused
 * at compile time.
 *
 * Shared words are accessed through C11 atomics so that the protocol is correct
 * under the C11 memory model on every architecture (aarch64 as well as x86-64),
 * not merely on strongly ordered CPUs.
 */
#ifndef SHMTF_SEGMENT_H
#define SHMTF_SEGMENT_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "shmtf segments are little-endian; this host is not"
#endif

_Static_assert(sizeof(_Atomic uint64_t) == 8, "64-bit atomics must be plain 8-byte words");
_Static_assert(sizeof(_Atomic uint32_t) == 4, "32-bit atomics must be plain 4-byte words");
_Static_assert(ATOMIC_LLONG_LOCK_FREE == 2, "64-bit atomics must be lock-free (readers map read-only)");
_Static_assert(sizeof(double) == 8, "IEEE-754 binary64 doubles required");

/* ---- format constants (docs/format.md, "Header") ---- */
#define SHMTF_MAGIC "SHMTFSEG"
#define SHMTF_MAGIC_LEN 8
#define SHMTF_FORMAT_VERSION 2u
#define SHMTF_HEADER_SIZE 4096u

/* header field offsets */
#define H_MAGIC 0
#define H_VERSION 8
#define H_HEADER_SIZE 12
#define H_SEGMENT_SIZE 16
#define H_MAX_FRAMES 24
#define H_RING_CAPACITY 28
#define H_NAME_CAPACITY 32
#define H_FRAME_STRIDE 36
#define H_FRAMES_OFFSET 40
#define H_CACHE_TIME 48
#define H_INCARNATION 56
#define H_WRITER_PID 64
#define H_STATE 68
#define H_CREATED_NS 72
#define H_HEARTBEAT_NS 80
#define H_WRITER_TIME_NS 88
#define H_CLOCK_KIND 96
#define H_FRAME_COUNT 100
#define H_STORED 104
#define H_OVERWRITTEN 112
#define H_CLEARS 120
#define H_MESSAGES 128
#define H_REJECTED 136 /* SHMTF_N_REASONS x u64 */
#define SHMTF_N_REASONS 16
#define H_NOTIFY 264            /* u32 futex word: +1 (release) after every change of the segment */
#define H_NOTIFY_RESERVED 268   /* u32, 0 */
#define H_AUTHORITY_CHANGES 272 /* u64: total of the frames' F_AUTH_CHANGES */

/* writer states */
#define STATE_INITIALIZING 0u
#define STATE_OPEN 1u
#define STATE_CLOSED 2u
#define STATE_SUPERSEDED 3u

/* header clock kinds (H_CLOCK_KIND): which clock H_WRITER_TIME_NS follows */
#define CLOCK_KIND_SYSTEM 0u
#define CLOCK_KIND_SIM 1u /* the writer follows /clock (use_sim_time) */

/* rejection reasons: index into the H_REJECTED counter array */
enum shmtf_reason {
    R_STORED = 0, /* not a rejection: slot 0 of the array is unused */
    R_SELF_TRANSFORM = 1,
    R_NO_CHILD_FRAME_ID = 2,
    R_NO_FRAME_ID = 3,
    R_NAN_INPUT = 4,
    R_DENORMALIZED_QUATERNION = 5,
    R_OLD_DATA = 6,
    R_FRAME_CAPACITY = 7,
    R_NAME_TOO_LONG = 8,
    R_DUPLICATE = 9,
    R_MALFORMED_MESSAGE = 10,
    R_RING_FULL = 11,
    R_INVALID_NAME = 12, /* a frame id that is not UTF-8 */
};

/* frame record field offsets (docs/format.md, "Frame record") */
#define F_SEQ 0
#define F_KIND 8
#define F_START 12
#define F_COUNT 16
#define F_NAME_LEN 20
#define F_INSERTS 24
#define F_LAST_INSERT_NS 32
#define F_AUTH_LEN 40
#define F_OTHER_AUTH_LEN 44
#define F_AUTHORITY 48
#define SHMTF_AUTHORITY_CAPACITY 64
#define F_OTHER_AUTHORITY 112 /* the authority before the last change of authority */
#define F_AUTH_CHANGES 176    /* u64: times a sample came with another authority than the last */
#define F_RESERVED 184        /* u64, 0 */
#define F_NAME 192
#define KIND_NONE 0u    /* known only as a parent: no cache */
#define KIND_DYNAMIC 1u /* a time cache of up to ring_capacity samples */
#define KIND_STATIC 2u  /* one timeless sample */

/* sample field offsets */
#define S_STAMP 0
#define S_PARENT 8
#define S_T 16
#define S_Q 40
#define SHMTF_SAMPLE_SIZE 72

/* limits a reader accepts from a header before it trusts any offset */
#define SHMTF_MAX_FRAMES_LIMIT (1u << 20)
#define SHMTF_MAX_RING_LIMIT (1u << 20)
#define SHMTF_MAX_NAME_LIMIT 4096u
#define SHMTF_MAX_GRAPH_DEPTH 1000u /* tf2's MAX_GRAPH_DEPTH */
#define SHMTF_SPINS 2000u                   /* busy-wait rounds before sleeping */
#define SHMTF_CONTENDED_NS 500000000LL      /* a frame busy this long: the writer died mid-write */

/* ---- atomic accessors over raw shared memory ---- */
static inline uint64_t ld64(const uint8_t *p) {
    return atomic_load_explicit((_Atomic uint64_t *)(void *)p, memory_order_relaxed);
}
static inline uint64_t ld64_acq(const uint8_t *p) {
    return atomic_load_explicit((_Atomic uint64_t *)(void *)p, memory_order_acquire);
}
static inline uint32_t ld32(const uint8_t *p) {
    return atomic_load_explicit((_Atomic uint32_t *)(void *)p, memory_order_relaxed);
}
static inline uint32_t ld32_acq(const uint8_t *p) {
    return atomic_load_explicit((_Atomic uint32_t *)(void *)p, memory_order_acquire);
}
static inline void st64(uint8_t *p, uint64_t v) {
    atomic_store_explicit((_Atomic uint64_t *)(void *)p, v, memory_order_relaxed);
}
static inline void st64_rel(uint8_t *p, uint64_t v) {
    atomic_store_explicit((_Atomic uint64_t *)(void *)p, v, memory_order_release);
}
static inline void st32(uint8_t *p, uint32_t v) {
    atomic_store_explicit((_Atomic uint32_t *)(void *)p, v, memory_order_relaxed);
}
static inline void st32_rel(uint8_t *p, uint32_t v) {
    atomic_store_explicit((_Atomic uint32_t *)(void *)p, v, memory_order_release);
}
static inline double ldf64(const uint8_t *p) {
    uint64_t bits = ld64(p);
    double d;
    memcpy(&d, &bits, sizeof d);
    return d;
}
static inline void stf64(uint8_t *p, double d) {
    uint64_t bits;
    memcpy(&bits, &d, sizeof bits);
    st64(p, bits);
}
/* The writer's notify word (H_NOTIFY): one more change for readers waiting on it. Only the
 * increment: waking the waiters (FUTEX_WAKE) is the caller's. */
static inline void seg_notify(uint8_t *base) {
    _Atomic uint32_t *w = (_Atomic uint32_t *)(void *)(base + H_NOTIFY);
    atomic_store_explicit(w, atomic_load_explicit(w, memory_order_relaxed) + 1u, memory_order_release);
}
static inline void cpu_relax(void) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __asm__ __volatile__("yield");
#endif
}

/* ---- a validated view of a segment ---- */
typedef struct {
    uint8_t *base;          /* start of the mapping (read-only for readers) */
    uint64_t size;          /* bytes mapped */
    uint32_t max_frames;
    uint32_t ring_capacity;
    uint32_t name_capacity;
    uint32_t frame_stride;
    uint64_t frames_offset;
    uint64_t samples_offset; /* within a frame record */
    int64_t cache_time_ns;
    uint64_t incarnation;
} seg_t;

/* one transform sample */
typedef struct {
    int64_t stamp;
    uint32_t parent; /* tf2 compact id: frame index + 1, 0 = none */
    double t[3];
    double q[4]; /* x, y, z, w */
} sample_t;

/* Layout arithmetic shared by the writer (create) and the reader (validate). */
uint64_t shmtf_samples_offset(uint32_t name_capacity);
uint64_t shmtf_frame_stride(uint32_t name_capacity, uint32_t ring_capacity);
uint64_t shmtf_segment_size(uint32_t max_frames, uint32_t name_capacity, uint32_t ring_capacity);

/*
 * Check a header and fill `seg`. Returns NULL on success, or a static string
 * saying what is wrong (the caller raises). `*version_out` receives the
 * segment's format version even when it does not match.
 */
const char *seg_validate(seg_t *seg, uint8_t *base, uint64_t size, uint32_t *version_out);
/* The error seg_validate returns for a segment of another format version. */
extern const char SEG_ERR_VERSION[];

static inline uint8_t *seg_frame(const seg_t *s, uint32_t idx) {
    return s->base + s->frames_offset + (uint64_t)idx * s->frame_stride;
}
static inline uint8_t *seg_slot(const seg_t *s, uint8_t *frame, uint32_t pos) {
    return frame + s->samples_offset + (uint64_t)pos * SHMTF_SAMPLE_SIZE;
}

/* Ring position of the i-th oldest sample; callers guarantee start < capacity and i < capacity,
 * so one conditional subtraction replaces a (slow) division. */
static inline uint32_t ring_pos(const seg_t *s, uint32_t start, uint32_t i) {
    uint32_t pos = start + i;
    return pos >= s->ring_capacity ? pos - s->ring_capacity : pos;
}

static inline void sample_load(const uint8_t *slot, sample_t *out) {
    out->stamp = (int64_t)ld64(slot + S_STAMP);
    out->parent = ld32(slot + S_PARENT);
    for (int i = 0; i < 3; i++) out->t[i] = ldf64(slot + S_T + 8 * i);
    for (int i = 0; i < 4; i++) out->q[i] = ldf64(slot + S_Q + 8 * i);
}
static inline void sample_store(uint8_t *slot, const sample_t *in) {
    st64(slot + S_STAMP, (uint64_t)in->stamp);
    st32(slot + S_PARENT, in->parent);
    st32(slot + S_PARENT + 4, 0);
    for (int i = 0; i < 3; i++) stf64(slot + S_T + 8 * i, in->t[i]);
    for (int i = 0; i < 4; i++) stf64(slot + S_Q + 8 * i, in->q[i]);
}

/* seqlock, reader side: see docs/format.md, "Read protocol" */
static inline uint64_t seq_read_begin(const uint8_t *frame) { return ld64_acq(frame + F_SEQ); }
static inline int seq_read_retry(const uint8_t *frame, uint64_t begin) {
    atomic_thread_fence(memory_order_acquire);
    return ld64(frame + F_SEQ) != begin;
}
/* seqlock, writer side (single writer) */
static inline uint64_t seq_write_begin(uint8_t *frame) {
    uint64_t s = ld64(frame + F_SEQ);
    st64(frame + F_SEQ, s + 1);
    atomic_thread_fence(memory_order_release);
    return s + 1;
}
static inline void seq_write_end(uint8_t *frame, uint64_t odd) { st64_rel(frame + F_SEQ, odd + 1); }

#endif
