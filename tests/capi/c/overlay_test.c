/*
 * overlay_test: the core's overlay (shmtf/core/overlay.h) on its own, for tests/capi/test_overlay.py.
 * Compiled with the core's sources (no Python): builds a shared and a local segment in memory with
 * the store, links them, and prints what the overlay answers, one line per question:
 *
 *   find NAME ID        the canonical id of a name (local frames from 2097152, SHMTF_LOCAL_BASE)
 *   lookup T S X Y Z    the translation of lookup(T, S) at time 0 through both segments
 *   order N1 N2 ...     every frame in the Buffer's order
 *   text                then tf2's allFramesAsString over both, verbatim
 *
 * The scenario: shared map -> odom -> base (a writer's), then local base -> tool, then a local
 * map -> odom that shadows the shared one (a Buffer's set_transform), each step printed.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "lookup.h"
#include "names.h"
#include "overlay.h"
#include "store.h"
#include "text.h"

typedef struct {
    uint8_t *base;
    uint64_t size;
    store_t st;
    seg_t seg;
    shmtf_names_t names;
} segment_t;

static void die(const char *what) {
    fprintf(stderr, "overlay_test: %s\n", what);
    exit(1);
}

static void make(segment_t *s) {
    s->size = shmtf_segment_size(16, 32, 8);
    s->base = aligned_alloc(4096, s->size);
    if (!s->base) die("out of memory");
    memset(s->base, 0, s->size);
    const char *why = store_format(s->base, s->size, 16, 8, 32, 10000000000LL, 1, 1, 1);
    if (why || (why = store_open(&s->st, s->base, s->size))) die(why);
    uint32_t version;
    if ((why = seg_validate(&s->seg, s->base, s->size, &version))) die(why);
    ntab_init(&s->names);
}

static void put(segment_t *s, const char *parent, const char *child, double x, double y, double z) {
    tf_in_t in = {parent, strlen(parent), child, strlen(child), 1000000000LL, {x, y, z}, {0, 0, 0, 1}};
    uint32_t all;
    if (store_set(&s->st, &in, 1, "test", 4, 1, &all) != 0) die("store_set refused a transform");
}

static void sync(ov_t *ov, segment_t *shared, segment_t *local) {
    char why[160];
    if (ntab_refresh(&shared->names, &shared->seg, why, sizeof why) ||
        ntab_refresh(&local->names, &local->seg, why, sizeof why))
        die(why);
    uint32_t bad;
    if (ov_stale(ov) && ov_rebuild(ov, &bad) != GD_OK) die("ov_rebuild failed");
}

static void report(const ov_t *ov, ov_born_t *born, const char *const *names, int n) {
    for (int i = 0; i < n; i++) printf("find %s %u\n", names[i], ov_find(ov, names[i], strlen(names[i])));
    walk_ctx_t ctx, lctx;
    walk_ctx_init(&ctx, ov->shared);
    walk_ctx_init(&lctx, ov->local);
    ov_bind(ov, &ctx, &lctx);
    uint32_t t = ov_find(ov, "map", 3), s = ov_find(ov, names[n - 1], strlen(names[n - 1]));
    xform_t x;
    int64_t stamp;
    walk_err_t err;
    if (shmtf_lookup(&ctx, t, s, 0, &x, &stamp, &err) != WALK_OK) die("lookup failed");
    printf("lookup map %s %g %g %g\n", names[n - 1], x.t[0], x.t[1], x.t[2]);
    uint32_t k;
    uint32_t *order = ov_order(ov, born, &k);
    if (!order) die("out of memory");
    printf("order");
    for (uint32_t i = 0; i < k; i++) printf(" %s", ov_name(ov, order[i], NULL));
    printf("\n");
    free(order);
    strbuf_t b;
    sb_init(&b);
    if (ov_all_frames_as_string(ov, born, &b) != 0) die("text failed");
    printf("text %zu\n%s", b.len, sb_str(&b));
    sb_free(&b);
}

int main(void) {
    segment_t shared, local;
    make(&shared);
    make(&local);
    put(&shared, "map", "odom", 1, 0, 0);
    put(&shared, "odom", "base", 0, 1, 0);
    ov_t ov;
    ov_born_t born = {0};
    if (ov_init(&ov, &shared.seg, &shared.names, &local.seg, &local.names) != 0) die("ov_init");
    put(&local, "base", "tool", 0, 0, 1); /* a Buffer's own frame, learned after the shared ones */
    if (ov_born_note(&born, &local.seg, 3) != 0) die("born");
    sync(&ov, &shared, &local);
    const char *step1[] = {"map", "odom", "base", "tool"};
    report(&ov, &born, step1, 4);
    put(&local, "map", "odom", 5, 0, 0); /* shadows the shared odom: the Buffer's data is its own */
    if (ov_born_note(&born, &local.seg, 3) != 0) die("born");
    ov.gen++; /* the local data set changed (a frame's first sample) */
    sync(&ov, &shared, &local);
    report(&ov, &born, step1, 4);
    ov_born_free(&born);
    ov_free(&ov);
    return 0;
}
