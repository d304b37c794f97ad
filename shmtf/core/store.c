/*
 * The single writer: segment creation, the frame name index and tf2's insert rules
 * (BufferCore::setTransformImpl, TimeCache::insertData, StaticCache::insertData).
 */
#include <math.h>
#include <stdlib.h>

#include "names.h" /* shmtf_utf8_valid: one UTF-8 check for names and authorities */
#include "store.h"
#include "tfmath.h"
#include "timerange.h"

static void counter_add(uint8_t *p, uint64_t n) { st64(p, ld64(p) + n); }

const char *store_format(uint8_t *base, uint64_t size, uint32_t max_frames, uint32_t ring_capacity,
                         uint32_t name_capacity, int64_t cache_time_ns, uint64_t incarnation,
                         uint32_t pid, uint64_t created_ns) {
    if (max_frames == 0 || max_frames > SHMTF_MAX_FRAMES_LIMIT) return "max_frames out of range";
    if (ring_capacity < 2 || ring_capacity > SHMTF_MAX_RING_LIMIT) return "ring_capacity out of range";
    if (name_capacity == 0 || name_capacity > SHMTF_MAX_NAME_LIMIT || name_capacity % 8)
        return "name_capacity must be a multiple of 8 from 8 to 4096";
    if (cache_time_ns <= 0) return "cache time must be positive";
    if (cache_time_ns > SHMTF_CACHE_TIME_MAX)
        return "cache time must fit a builtin_interfaces/Duration (at most 2^31 s - 1 ns)";
    uint64_t need = shmtf_segment_size(max_frames, name_capacity, ring_capacity);
    if (size < need) return "segment smaller than its capacities need";
    st32(base + H_VERSION, SHMTF_FORMAT_VERSION);
    st32(base + H_HEADER_SIZE, SHMTF_HEADER_SIZE);
    st64(base + H_SEGMENT_SIZE, need);
    st32(base + H_MAX_FRAMES, max_frames);
    st32(base + H_RING_CAPACITY, ring_capacity);
    st32(base + H_NAME_CAPACITY, name_capacity);
    st32(base + H_FRAME_STRIDE, (uint32_t)shmtf_frame_stride(name_capacity, ring_capacity));
    st64(base + H_FRAMES_OFFSET, SHMTF_HEADER_SIZE);
    st64(base + H_CACHE_TIME, (uint64_t)cache_time_ns);
    st64(base + H_INCARNATION, incarnation);
    st32(base + H_WRITER_PID, pid);
    st64(base + H_CREATED_NS, created_ns);
    st32(base + H_STATE, STATE_INITIALIZING);
    /* The magic goes last, after a release fence: a reader that sees it sees a whole header. */
    atomic_thread_fence(memory_order_release);
    memcpy(base + H_MAGIC, SHMTF_MAGIC, SHMTF_MAGIC_LEN);
    atomic_thread_fence(memory_order_release);
    st32_rel(base + H_STATE, STATE_OPEN);
    return NULL;
}

static uint32_t name_hash(const char *s, size_t n) {
    uint32_t h = 2166136261u;
    for (size_t i = 0; i < n; i++) h = (h ^ (uint8_t)s[i]) * 16777619u;
    return h;
}

static int name_equals(const store_t *st, uint32_t id, const char *s, size_t n) {
    const uint8_t *fr = seg_frame(&st->seg, id - 1);
    return ld32(fr + F_NAME_LEN) == n && memcmp(fr + F_NAME, s, n) == 0;
}

uint32_t store_find(const store_t *st, const char *name, size_t len) {
    uint32_t i = name_hash(name, len) & st->hash_mask;
    while (st->hash[i]) {
        if (name_equals(st, st->hash[i], name, len)) return st->hash[i];
        i = (i + 1) & st->hash_mask;
    }
    return 0;
}

static void hash_insert(store_t *st, uint32_t id, const char *name, size_t len) {
    uint32_t i = name_hash(name, len) & st->hash_mask;
    while (st->hash[i]) i = (i + 1) & st->hash_mask;
    st->hash[i] = id;
}

const char *store_open(store_t *st, uint8_t *base, uint64_t size) {
    uint32_t version;
    const char *why = seg_validate(&st->seg, base, size, &version);
    if (why) return why;
    uint32_t slots = 16;
    while (slots < 2 * st->seg.max_frames) slots <<= 1;
    st->hash = calloc(slots, sizeof *st->hash);
    if (!st->hash) return "out of memory";
    st->hash_mask = slots - 1;
    st->frame_count = ld32(base + H_FRAME_COUNT);
    if (st->frame_count > st->seg.max_frames) return "frame count exceeds capacity";
    for (uint32_t id = 1; id <= st->frame_count; id++) {
        const uint8_t *fr = seg_frame(&st->seg, id - 1);
        uint32_t n = ld32(fr + F_NAME_LEN);
        if (n > st->seg.name_capacity) return "frame name length out of range";
        hash_insert(st, id, (const char *)fr + F_NAME, n);
    }
    return NULL;
}

void store_release(store_t *st) {
    free(st->hash);
    st->hash = NULL;
}


void store_count(store_t *st, int reason) {
    if (reason > 0 && reason < SHMTF_N_REASONS) counter_add(st->seg.base + H_REJECTED + 8 * reason, 1);
}

/* Publish a new frame: name first, then the count with release, so readers never see a half name. */
static uint32_t frame_allocate(store_t *st, const char *name, size_t len) {
    uint32_t id = st->frame_count + 1;
    uint8_t *fr = seg_frame(&st->seg, id - 1);
    memcpy(fr + F_NAME, name, len);
    memset(fr + F_NAME + len, 0, st->seg.name_capacity - len);
    st32(fr + F_NAME_LEN, (uint32_t)len);
    st32(fr + F_KIND, KIND_NONE);
    hash_insert(st, id, name, len);
    st->frame_count = id;
    st32_rel(st->seg.base + H_FRAME_COUNT, id);
    return id;
}


static void strip_slash(const char **s, size_t *n) {
    if (*n > 0 && (*s)[0] == '/') {
        (*s)++;
        (*n)--;
    }
}

/*
 * tf2 BufferCore::setTransform builds a tf2::Transform from the message: its rotation is the
 * matrix of Matrix3x3::setRotation (factor 2 / |q|^2), and everything after (the checks and the
 * stored sample) sees getRotation() of that matrix, never the quaternion as it came. So any
 * finite non-zero quaternion becomes a unit one; zero gives NaN (both checks fail); a squared
 * norm that overflows gives the factor 0, the identity matrix, and the identity quaternion.
 */
void store_rotation_read_back(const double q_in[4], double q_out[4]) {
    double m[9];
    matrix_from_quat(q_in, m);
    quat_from_matrix(m, q_out);
}

/* tf2 setTransformImpl's checks, on the read-back rotation; a bit per reason that applies. */
static uint32_t validate(const tf_in_t *in) {
    uint32_t bad = 0;
    if (in->child_len == in->parent_len && memcmp(in->child, in->parent, in->child_len) == 0)
        bad |= 1u << R_SELF_TRANSFORM;
    if (in->child_len == 0) bad |= 1u << R_NO_CHILD_FRAME_ID;
    if (in->parent_len == 0) bad |= 1u << R_NO_FRAME_ID;
    if (isnan(in->t[0]) || isnan(in->t[1]) || isnan(in->t[2]) || isnan(in->q[0]) || isnan(in->q[1]) ||
        isnan(in->q[2]) || isnan(in->q[3]))
        bad |= 1u << R_NAN_INPUT;
    /* tf2's operand order: w, x, y, z */
    double n2 = in->q[3] * in->q[3] + in->q[0] * in->q[0] + in->q[1] * in->q[1] + in->q[2] * in->q[2];
    if (!(fabs(n2 - 1.0) < 10e-3)) bad |= 1u << R_DENORMALIZED_QUATERNION;
    return bad;
}

/* How many bytes of authority a[0..n) fit in a frame record: at most 63, not inside a UTF-8 sequence. */
static size_t authority_fit(const char *a, size_t n) {
    if (n >= SHMTF_AUTHORITY_CAPACITY) {
        n = SHMTF_AUTHORITY_CAPACITY - 1;
        while (n > 0 && ((uint8_t)a[n] & 0xC0) == 0x80) n--; /* do not cut a UTF-8 sequence */
    }
    return n;
}

static void put_bytes(uint8_t *dst, const uint8_t *src, size_t n) {
    for (size_t i = 0; i < n; i++)
        atomic_store_explicit((_Atomic uint8_t *)(dst + i), src[i], memory_order_relaxed);
}

/*
 * tf2 records the authority of every successful setTransform (a dropped exact copy included).
 * When it differs from the frame's current non-empty one, the current one is kept as the
 * "other" authority and the change is counted (format v2: a frame with two publishers shows).
 * Inside the frame's seqlock section.
 */
static void write_authority(store_t *st, uint8_t *fr, const char *a, size_t n) {
    n = authority_fit(a, n);
    uint32_t cur = ld32(fr + F_AUTH_LEN);
    if (cur > 0 && cur < SHMTF_AUTHORITY_CAPACITY &&
        (cur != n || memcmp(fr + F_AUTHORITY, a, n) != 0)) {
        put_bytes(fr + F_OTHER_AUTHORITY, fr + F_AUTHORITY, cur);
        st32(fr + F_OTHER_AUTH_LEN, cur);
        counter_add(fr + F_AUTH_CHANGES, 1);
        counter_add(st->seg.base + H_AUTHORITY_CHANGES, 1);
    }
    put_bytes(fr + F_AUTHORITY, (const uint8_t *)a, n);
    st32(fr + F_AUTH_LEN, (uint32_t)n);
}

static int64_t ring_stamp(const seg_t *s, uint8_t *fr, uint32_t start, uint32_t i) {
    return (int64_t)ld64(seg_slot(s, fr, ring_pos(s, start, i)) + S_STAMP);
}

static void ring_copy(const seg_t *s, uint8_t *fr, uint32_t start, uint32_t from, uint32_t to) {
    sample_t tmp;
    sample_load(seg_slot(s, fr, ring_pos(s, start, from)), &tmp);
    sample_store(seg_slot(s, fr, ring_pos(s, start, to)), &tmp);
}

/* Ring indices read back from a damaged segment: out of range, the ring cannot be trusted and is
 * taken as empty (its history is lost; every write stays inside the frame's own slots). */
static void ring_indices_repair(const seg_t *s, uint32_t *start, uint32_t *count) {
    if (*start >= s->ring_capacity || *count > s->ring_capacity) *start = *count = 0;
}

/* tf2 TransformStorage::operator==: every field compared with == (so 0.0 equals -0.0). */
static int sample_equal(const sample_t *a, const sample_t *b) {
    return a->stamp == b->stamp && a->parent == b->parent && a->t[0] == b->t[0] && a->t[1] == b->t[1] &&
           a->t[2] == b->t[2] && a->q[0] == b->q[0] && a->q[1] == b->q[1] && a->q[2] == b->q[2] &&
           a->q[3] == b->q[3];
}

/*
 * tf2 TimeCache::insertData inside one seqlock write section. Returns R_STORED or a reason.
 *
 * tf2 keeps a list newest first and inserts before the first element whose stamp is <= the new
 * one; this ring is oldest first, so the new sample goes after every sample with a stamp <= its
 * own: among equal stamps, a later insert sits at a higher index. Only an exact copy of a sample
 * at that stamp is dropped (R_DUPLICATE; tf2 still reports success).
 */
static int insert_dynamic(store_t *st, uint8_t *fr, const sample_t *smp) {
    const seg_t *s = &st->seg;
    uint32_t start = ld32(fr + F_START), count = ld32(fr + F_COUNT);
    ring_indices_repair(s, &start, &count);
    int64_t cache = s->cache_time_ns;
    /* tf2 takes the newest stamp before it prunes (the prune never removes the newest) */
    int64_t latest = count ? ring_stamp(s, fr, start, count - 1) : 0;
    /* (1) prune: drop samples older than the cache window, measured from the newest.
     * `oldest + cache < latest` and `stamp < latest - cache` are tested exactly, without
     * computing either sum: stored stamps, read back from shared memory, may be out of range
     * (timerange.h) and the header's cache time may be any positive int64. */
    while (count && older_than_window(ring_stamp(s, fr, start, 0), cache, latest)) {
        start = (start + 1) % s->ring_capacity;
        count--;
    }
    int reason = R_STORED;
    if (count && older_than_window(smp->stamp, cache, latest)) {
        reason = R_OLD_DATA;
        goto done;
    }
    /* (2) position: the number of samples with a stamp <= the new one */
    uint32_t lo = 0, hi = count;
    while (lo < hi) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (ring_stamp(s, fr, start, mid) <= smp->stamp) lo = mid + 1;
        else hi = mid;
    }
    uint32_t pos = lo;
    /* (3) an exact copy among the samples at that stamp (tf2 scans them newest first) */
    for (uint32_t i = pos; i > 0 && ring_stamp(s, fr, start, i - 1) == smp->stamp; i--) {
        sample_t old;
        sample_load(seg_slot(s, fr, ring_pos(s, start, i - 1)), &old);
        if (sample_equal(&old, smp)) {
            reason = R_DUPLICATE;
            goto done;
        }
    }
    /* (4) insert; a full ring first loses its oldest sample (tf2's list has no bound) */
    if (count == s->ring_capacity) {
        counter_add(s->base + H_OVERWRITTEN, 1);
        if (pos == 0) { /* the new sample is older than all: it is the one that does not fit */
            reason = R_RING_FULL;
            goto done;
        }
        start = (start + 1) % s->ring_capacity;
        count--;
        pos--;
    }
    for (uint32_t i = count; i > pos; i--) ring_copy(s, fr, start, i - 1, i);
    sample_store(seg_slot(s, fr, ring_pos(s, start, pos)), smp);
    count++;
done:
    st32(fr + F_START, start);
    st32(fr + F_COUNT, count);
    return reason;
}

int store_set(store_t *st, const tf_in_t *in_raw, int is_static, const char *authority, size_t auth_len,
              uint64_t now_ns, uint32_t *all_reasons) {
    tf_in_t in;
    int reason = store_check(in_raw, &in, st->seg.name_capacity, all_reasons, 1);
    if (reason != R_STORED) {
        store_count(st, reason);
        return reason;
    }
    uint32_t child = store_find(st, in.child, in.child_len);
    uint32_t parent = store_find(st, in.parent, in.parent_len);
    uint32_t need = (child == 0) + (parent == 0);
    if (st->frame_count + need > st->seg.max_frames) {
        store_count(st, R_FRAME_CAPACITY);
        return R_FRAME_CAPACITY;
    }
    /* tf2 numbers the child before the parent */
    if (!child) child = frame_allocate(st, in.child, in.child_len);
    if (!parent) parent = frame_allocate(st, in.parent, in.parent_len);

    sample_t smp = {.stamp = in.stamp, .parent = parent};
    memcpy(smp.t, in.t, sizeof smp.t);
    memcpy(smp.q, in.q, sizeof smp.q);

    uint8_t *fr = seg_frame(&st->seg, child - 1);
    uint64_t odd = seq_write_begin(fr);
    uint32_t kind = ld32(fr + F_KIND);
    uint32_t want = is_static ? KIND_STATIC : KIND_DYNAMIC;
    if (kind != want) { /* a new cache, or a switch between static and dynamic: history is dropped */
        st32(fr + F_KIND, want);
        st32(fr + F_START, 0);
        st32(fr + F_COUNT, 0);
    }
    if (is_static) {
        sample_store(seg_slot(&st->seg, fr, 0), &smp);
        st32(fr + F_START, 0);
        st32(fr + F_COUNT, 1);
    } else {
        reason = insert_dynamic(st, fr, &smp);
    }
    if (reason == R_STORED || reason == R_DUPLICATE) /* tf2 counts a duplicate as a success */
        write_authority(st, fr, authority, auth_len);
    if (reason == R_STORED) {
        st64(fr + F_INSERTS, ld64(fr + F_INSERTS) + 1);
        st64(fr + F_LAST_INSERT_NS, now_ns);
    }
    seq_write_end(fr, odd);
    if (reason == R_STORED) counter_add(st->seg.base + H_STORED, 1);
    else if (reason != R_RING_FULL) store_count(st, reason);
    seg_notify(st->seg.base); /* a frame record (and perhaps the frame table) was written */
    return reason;
}

void store_clear(store_t *st) {
    for (uint32_t id = 1; id <= st->frame_count; id++) {
        uint8_t *fr = seg_frame(&st->seg, id - 1);
        if (ld32(fr + F_KIND) != KIND_DYNAMIC) continue;
        uint64_t odd = seq_write_begin(fr);
        st32(fr + F_START, 0);
        st32(fr + F_COUNT, 0);
        seq_write_end(fr, odd);
    }
    counter_add(st->seg.base + H_CLEARS, 1);
    seg_notify(st->seg.base);
}

/* ================================================================ bulk load (shmtf.bag)
 *
 * A recording is loaded into a fresh segment by shmtf/core/bagload.c, which applies tf2's
 * insert rules to each frame's history in process memory and then writes every frame once.
 * These three functions are its only ways into the segment; they reuse the helpers above, so a
 * transform is judged, named and stored as store_set judges, names and stores it (store_set
 * judges through store_check too: one set of checks). */

int store_check(const tf_in_t *in_raw, tf_in_t *out, uint32_t name_capacity, uint32_t *all_reasons,
                int check_utf8) {
    *out = *in_raw;
    store_rotation_read_back(in_raw->q, out->q);
    strip_slash(&out->child, &out->child_len);
    strip_slash(&out->parent, &out->parent_len);
    uint32_t bad = validate(out);
    if (all_reasons) *all_reasons = bad;
    if (bad) {
        for (int r = R_SELF_TRANSFORM; r <= R_DENORMALIZED_QUATERNION; r++)
            if (bad & (1u << r)) return r;
    }
    if (!stamp_in_range(out->stamp)) return R_MALFORMED_MESSAGE;
    if (out->child_len > name_capacity || out->parent_len > name_capacity) return R_NAME_TOO_LONG;
    if (check_utf8 && /* one rule for every path: valid UTF-8 and no embedded NUL */
        (!shmtf_utf8_valid(out->child, out->child_len) || !shmtf_utf8_valid(out->parent, out->parent_len) ||
         memchr(out->child, 0, out->child_len) || memchr(out->parent, 0, out->parent_len)))
        return R_INVALID_NAME;
    return R_STORED;
}

uint32_t store_load_frame(store_t *st, const char *name, size_t len, uint32_t kind, const sample_t *v,
                          uint32_t n, const char *authority, size_t auth_len, uint64_t inserts,
                          uint64_t now_ns) {
    if (len > st->seg.name_capacity || st->frame_count >= st->seg.max_frames || store_find(st, name, len))
        return 0;
    if (n > (kind == KIND_STATIC ? 1u : kind == KIND_DYNAMIC ? st->seg.ring_capacity : 0u)) return 0;
    uint32_t id = frame_allocate(st, name, len);
    uint8_t *fr = seg_frame(&st->seg, id - 1);
    uint64_t odd = seq_write_begin(fr);
    st32(fr + F_KIND, kind);
    if (v) /* NULL: store_load_samples put them in place before the frame was published */
        for (uint32_t i = 0; i < n; i++) sample_store(seg_slot(&st->seg, fr, i), &v[i]);
    st32(fr + F_START, 0);
    st32(fr + F_COUNT, n);
    if (authority) write_authority(st, fr, authority, auth_len);
    if (inserts) {
        st64(fr + F_INSERTS, inserts);
        st64(fr + F_LAST_INSERT_NS, now_ns);
    }
    seq_write_end(fr, odd);
    seg_notify(st->seg.base);
    return id;
}

int store_load_samples(const store_t *st, uint32_t id, const sample_t *v, uint32_t n) {
    if (id <= st->frame_count || id > st->seg.max_frames || n > st->seg.ring_capacity) return -1;
    uint8_t *fr = seg_frame(&st->seg, id - 1);
    for (uint32_t i = 0; i < n; i++) sample_store(seg_slot(&st->seg, fr, i), &v[i]);
    return 0;
}

void store_load_counts(store_t *st, uint64_t messages, uint64_t stored, uint64_t overwritten,
                       const uint64_t rejected[SHMTF_N_REASONS]) {
    uint8_t *b = st->seg.base;
    counter_add(b + H_MESSAGES, messages);
    counter_add(b + H_STORED, stored);
    counter_add(b + H_OVERWRITTEN, overwritten);
    for (int r = 1; r < SHMTF_N_REASONS; r++) counter_add(b + H_REJECTED + 8 * r, rejected[r]);
    seg_notify(b);
}

int store_sample_equal(const sample_t *a, const sample_t *b) { return sample_equal(a, b); }
