/*
 * The bulk load of a recording (see bagload.h).
 *
 * Each transform is judged by store_check (store_set's own checks), its frames are numbered as
 * store_set numbers them (child before parent, in bag order, only for transforms that pass), and
 * its sample goes into the child's history in process memory with TimeCache::insertData's rules,
 * as insert_dynamic applies them to a ring: prune from the newest, refuse old data, insert after
 * every sample with a stamp <= its own, drop an exact copy, a full ring (SHMTF_MAX_RING_LIMIT)
 * loses its oldest. A switch between static and dynamic drops the history. A recording's
 * samples come almost always in order, so the usual insert is an append, with no search and no
 * seqlock; the segment is written once at the end.
 */
#include "bagload.h"

#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#include "ingest.h"
#include "timerange.h"

static uint32_t hash_name(const char *s, size_t n) {
    uint32_t h = 2166136261u; /* FNV-1a */
    for (size_t i = 0; i < n; i++) h = (h ^ (uint8_t)s[i]) * 16777619u;
    return h;
}

int bl_init(bagload_t *bl, int64_t cache_ns) {
    memset(bl, 0, sizeof *bl);
    bl->cache_ns = cache_ns > 0 ? cache_ns : INT64_MAX;
    bl->ring_limit = SHMTF_MAX_RING_LIMIT;
    bl->min_stamp = INT64_MAX;
    bl->max_stamp = INT64_MIN;
    bl->slots = calloc(64, sizeof *bl->slots);
    if (!bl->slots) return -1;
    bl->slots_mask = 63;
    return 0;
}

void bl_free(bagload_t *bl) {
    for (uint32_t i = 0; i < bl->n_names; i++) {
        free(bl->names[i].name);
        free(bl->names[i].v);
    }
    for (int r = 0; r < SHMTF_N_REASONS; r++) {
        free(bl->first[r].child);
        free(bl->first[r].parent);
    }
    free(bl->names);
    free(bl->slots);
    free(bl->order);
    memset(bl, 0, sizeof *bl);
}

static int grow_slots(bagload_t *bl) {
    uint32_t cap = (bl->slots_mask + 1) * 2;
    uint32_t *slots = calloc(cap, sizeof *slots);
    if (!slots) return -1;
    for (uint32_t i = 0; i < bl->n_names; i++) {
        uint32_t j = hash_name(bl->names[i].name, bl->names[i].len) & (cap - 1);
        while (slots[j]) j = (j + 1) & (cap - 1);
        slots[j] = i + 1;
    }
    free(bl->slots);
    bl->slots = slots;
    bl->slots_mask = cap - 1;
    return 0;
}

/* The index of name (already stripped), added if new; -1 out of memory. */
static long intern(bagload_t *bl, const char *name, size_t len) {
    uint32_t j = hash_name(name, len) & bl->slots_mask;
    while (bl->slots[j]) {
        const bl_frame_t *f = &bl->names[bl->slots[j] - 1];
        if (f->len == len && memcmp(f->name, name, len) == 0) return (long)bl->slots[j] - 1;
        j = (j + 1) & bl->slots_mask;
    }
    if (bl->n_names == bl->cap_names) {
        uint32_t cap = bl->cap_names ? bl->cap_names * 2 : 64;
        bl_frame_t *names = realloc(bl->names, cap * sizeof *names);
        if (!names) return -1;
        bl->names = names;
        bl->cap_names = cap;
    }
    bl_frame_t *f = &bl->names[bl->n_names];
    memset(f, 0, sizeof *f);
    f->name = malloc(len + 1);
    if (!f->name) return -1;
    memcpy(f->name, name, len);
    f->name[len] = '\0';
    f->len = len;
    bl->slots[j] = ++bl->n_names;
    if ((bl->n_names + 1) * 2 > bl->slots_mask + 1 && grow_slots(bl) < 0) return -1;
    return (long)bl->n_names - 1;
}

static int number(bagload_t *bl, bl_frame_t *f, uint32_t idx) {
    if (bl->n_frames == bl->cap_order) {
        uint32_t cap = bl->cap_order ? bl->cap_order * 2 : 64;
        uint32_t *order = realloc(bl->order, (size_t)cap * sizeof *order);
        if (!order) return -1;
        bl->order = order;
        bl->cap_order = cap;
    }
    bl->order[bl->n_frames] = idx;
    f->id = ++bl->n_frames;
    if (f->len > bl->max_name) bl->max_name = f->len;
    return 0;
}

/* Room for one more sample at the end of f's history. */
static int make_room(bl_frame_t *f) {
    if (f->head + f->count < f->cap) return 0;
    if (f->head >= f->cap / 2 && f->head > 0) { /* pruned half of it away: slide down */
        memmove(f->v, f->v + f->head, (size_t)f->count * sizeof *f->v);
        f->head = 0;
        return 0;
    }
    uint32_t cap = f->cap ? f->cap * 2 : 256;
    sample_t *v = realloc(f->v, (size_t)cap * sizeof *v);
    if (!v) return -1;
    f->v = v;
    f->cap = cap;
    return 0;
}

/* TimeCache::insertData on f's history (insert_dynamic's rules, in process memory). */
static int insert(bagload_t *bl, bl_frame_t *f, const sample_t *smp) {
    sample_t *v = f->v + f->head;
    uint32_t count = f->count;
    int64_t latest = count ? v[count - 1].stamp : 0;
    while (count && older_than_window(v[0].stamp, bl->cache_ns, latest)) {
        v++;
        count--;
        f->head++;
    }
    f->count = count;
    if (count && older_than_window(smp->stamp, bl->cache_ns, latest)) return R_OLD_DATA;
    uint32_t pos;
    if (count == 0 || smp->stamp > v[count - 1].stamp) {
        pos = count; /* in order: after all, and no sample shares its stamp */
    } else {
        uint32_t lo = 0, hi = count;
        while (lo < hi) {
            uint32_t mid = lo + (hi - lo) / 2;
            if (v[mid].stamp <= smp->stamp) lo = mid + 1;
            else hi = mid;
        }
        pos = lo;
        for (uint32_t i = pos; i > 0 && v[i - 1].stamp == smp->stamp; i--)
            if (store_sample_equal(&v[i - 1], smp)) return R_DUPLICATE;
    }
    if (count == bl->ring_limit) {
        bl->overwritten++;
        if (pos == 0) return R_RING_FULL;
        f->head++;
        f->count = --count;
        pos--;
    }
    if (make_room(f) < 0) return -1;
    v = f->v + f->head;
    memmove(v + pos + 1, v + pos, (size_t)(count - pos) * sizeof *v);
    v[pos] = *smp;
    f->count = count + 1;
    return R_STORED;
}

static char *dup_bytes(const char *s, size_t n) {
    char *d = malloc(n + 1);
    if (d) {
        memcpy(d, s, n);
        d[n] = '\0';
    }
    return d;
}

static void refuse(bagload_t *bl, int reason, uint32_t all, const tf_in_t *raw) {
    if (reason != R_RING_FULL) bl->rejected[reason]++; /* a full ring counts as overwritten */
    if (reason == R_DUPLICATE) return; /* tf2 drops an exact copy silently: counted, not reported */
    bl_refusal_t *first = &bl->first[reason];
    if (first->count++ == 0) {
        first->all_reasons = all;
        first->child = dup_bytes(raw->child, raw->child_len);
        first->parent = dup_bytes(raw->parent, raw->parent_len);
        first->child_len = first->child ? raw->child_len : 0;
        first->parent_len = first->parent ? raw->parent_len : 0;
    }
}

/* One leading '/' off, as store_check (and tf2) strip it. */
static void stripped(const char **s, size_t *n) {
    if (*n > 0 && (*s)[0] == '/') (*s)++, (*n)--;
}

/* Whether frame index+1 `slot` is numbered and named s[0..n). */
static int slot_names(const bagload_t *bl, uint32_t slot, const char *s, size_t n) {
    if (!slot) return 0;
    const bl_frame_t *f = &bl->names[slot - 1];
    return f->id && f->len == n && memcmp(f->name, s, n) == 0;
}

/* store_set for the transform at position `at` of its message, into process memory. Returns 0,
 * or -1 out of memory. */
static int apply(bagload_t *bl, const tf_in_t *raw, int is_static, long at) {
    const char *cn = raw->child, *pn = raw->parent;
    size_t cl = raw->child_len, pl = raw->parent_len;
    stripped(&cn, &cl);
    stripped(&pn, &pl);
    int known = at < BL_SLOTS && slot_names(bl, bl->slot_child[at], cn, cl) &&
                slot_names(bl, bl->slot_parent[at], pn, pl);
    tf_in_t in;
    uint32_t all = 0;
    int reason = store_check(raw, &in, SHMTF_MAX_NAME_LIMIT, &all, !known);
    if (reason != R_STORED) {
        refuse(bl, reason, all, raw);
        return 0;
    }
    long ci, pi;
    if (known) {
        ci = (long)bl->slot_child[at] - 1;
        pi = (long)bl->slot_parent[at] - 1;
    } else {
        ci = intern(bl, in.child, in.child_len);
        pi = ci < 0 ? -1 : intern(bl, in.parent, in.parent_len);
        if (pi < 0) return -1;
    }
    bl_frame_t *c = &bl->names[ci], *p = &bl->names[pi];
    uint32_t need = (c->id == 0) + (p->id == 0);
    if ((uint64_t)bl->n_frames + need > SHMTF_MAX_FRAMES_LIMIT) {
        refuse(bl, R_FRAME_CAPACITY, 0, raw);
        return 0;
    }
    if (!c->id && number(bl, c, (uint32_t)ci) < 0) return -1; /* tf2 numbers the child first */
    if (!p->id && number(bl, p, (uint32_t)pi) < 0) return -1;
    if (at < BL_SLOTS) {
        bl->slot_child[at] = (uint32_t)ci + 1;
        bl->slot_parent[at] = (uint32_t)pi + 1;
    }
    sample_t smp;
    memset(&smp, 0, sizeof smp);
    smp.stamp = in.stamp;
    smp.parent = p->id;
    memcpy(smp.t, in.t, sizeof smp.t);
    memcpy(smp.q, in.q, sizeof smp.q);
    uint32_t want = is_static ? KIND_STATIC : KIND_DYNAMIC;
    if (c->kind != want) { /* a new cache, or a switch: the history is dropped */
        c->kind = want;
        c->head = c->count = 0;
    }
    if (is_static) {
        c->head = c->count = 0;
        if (make_room(c) < 0) return -1;
        c->v[0] = smp;
        c->count = 1;
        reason = R_STORED;
    } else {
        reason = insert(bl, c, &smp);
        if (reason < 0) return -1;
    }
    if (reason == R_STORED || reason == R_DUPLICATE) c->authored = 1;
    if (reason == R_STORED) {
        c->inserts++;
        bl->stored++;
        if (c->count > bl->ring_needed) {
            bl->ring_needed = c->count;
            bl->largest = (uint32_t)ci;
        }
    } else {
        refuse(bl, reason, all, raw);
    }
    return 0;
}

long bl_add(bagload_t *bl, const uint8_t *buf, size_t len, int is_static, const char **why) {
    tf_in_t *tfs = NULL;
    long n = cdr_parse_tfmessage(buf, len, &tfs, why);
    bl->messages++;
    if (n < 0) {
        bl->malformed++;
        bl->rejected[R_MALFORMED_MESSAGE]++;
        return -1;
    }
    for (long i = 0; i < n; i++) {
        if (tfs[i].stamp < bl->min_stamp) bl->min_stamp = tfs[i].stamp;
        if (tfs[i].stamp > bl->max_stamp) bl->max_stamp = tfs[i].stamp;
        if (apply(bl, &tfs[i], is_static, i) < 0) {
            free(tfs);
            return -2;
        }
    }
    bl->transforms += (uint64_t)n;
    free(tfs);
    return n;
}

void bl_refuse_message(bagload_t *bl) {
    bl->messages++;
    bl->malformed++;
    bl->rejected[R_MALFORMED_MESSAGE]++;
}

/* The samples of some frames into the segment, histories freed as they go (one thread's share). */
typedef struct {
    bagload_t *bl;
    store_t *st;
    const uint8_t *share; /* share[id - 1]: which thread writes frame id */
    uint8_t who;
} bl_writer_t;

static void *write_share(void *arg) {
    bl_writer_t *w = arg;
    for (uint32_t id = 1; id <= w->bl->n_frames; id++) {
        if (w->share[id - 1] != w->who) continue;
        bl_frame_t *f = &w->bl->names[w->bl->order[id - 1]];
        (void)store_load_samples(w->st, id, f->v + f->head, f->count); /* checked by bl_write */
        free(f->v);
        f->v = NULL;
        f->cap = 0;
    }
    return NULL;
}

const char *bl_write(bagload_t *bl, store_t *st, const char *authority, size_t auth_len, uint64_t now_ns) {
    if (st->frame_count != 0) return "the segment already has frames";
    if (bl->n_frames > st->seg.max_frames) return "the segment's capacities do not hold the recording";
    uint8_t *share = calloc(bl->n_frames ? bl->n_frames : 1, 1);
    if (!share) return "out of memory";
    /* Two shares of about equal samples: the samples are most of the segment's bytes, and its
     * pages are faulted in as they are first written, which two threads do faster than one. */
    uint64_t load[2] = {0, 0};
    for (uint32_t id = 1; id <= bl->n_frames; id++) {
        const bl_frame_t *f = &bl->names[bl->order[id - 1]];
        uint32_t cap = f->kind == KIND_STATIC ? 1u : f->kind == KIND_DYNAMIC ? st->seg.ring_capacity : 0u;
        if (f->count > cap || f->len > st->seg.name_capacity) {
            free(share);
            return "the segment's capacities do not hold the recording";
        }
        share[id - 1] = load[1] < load[0];
        load[share[id - 1]] += f->count;
    }
    bl_writer_t mine = {bl, st, share, 0}, theirs = {bl, st, share, 1};
    pthread_t thread;
    int threaded = load[1] > 0 && pthread_create(&thread, NULL, write_share, &theirs) == 0;
    write_share(&mine);
    if (threaded) pthread_join(thread, NULL);
    else write_share(&theirs);
    free(share);
    for (uint32_t id = 1; id <= bl->n_frames; id++) { /* publish, in id order */
        bl_frame_t *f = &bl->names[bl->order[id - 1]];
        const char *auth = f->authored ? authority : NULL;
        if (store_load_frame(st, f->name, f->len, f->kind, NULL, f->count, auth, auth_len, f->inserts,
                             now_ns) != id)
            return "the segment's capacities do not hold the recording";
        f->head = f->count = 0;
    }
    store_load_counts(st, bl->messages, bl->stored, bl->overwritten, bl->rejected);
    ingest_notify(st);
    return NULL;
}
