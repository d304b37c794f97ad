/* The overlay: a Buffer's local frames answered together with the shared segment's (overlay.h). */
#include "overlay.h"

#include <stdlib.h>
#include <string.h>

#include "shmtf.h" /* status codes */

int ov_init(ov_t *ov, const seg_t *shared, const shmtf_names_t *shared_names, const seg_t *local,
            const shmtf_names_t *local_names) {
    memset(ov, 0, sizeof *ov);
    ov->shared = shared;
    ov->local = local;
    ov->shared_names = shared_names;
    ov->local_names = local_names;
    ov->s2c = calloc((size_t)shared->max_frames + 1, sizeof(uint32_t));
    ov->s2l = calloc((size_t)shared->max_frames + 1, sizeof(uint32_t));
    ov->l2c = calloc((size_t)local->max_frames + 1, sizeof(uint32_t));
    ov->l2s = calloc((size_t)local->max_frames + 1, sizeof(uint32_t));
    ov->gen = 1; /* != seen_gen: the first sync builds the tables */
    if (!ov->s2c || !ov->s2l || !ov->l2c || !ov->l2s) {
        ov_free(ov);
        return SHMTF_E_NO_MEMORY;
    }
    return SHMTF_OK;
}

void ov_free(ov_t *ov) {
    free(ov->s2c);
    free(ov->s2l);
    free(ov->l2c);
    free(ov->l2s);
    ov->s2c = ov->s2l = ov->l2c = ov->l2s = NULL;
}

static uint32_t count_of(const seg_t *seg) {
    uint32_t fc = ld32_acq(seg->base + H_FRAME_COUNT);
    return fc > seg->max_frames ? seg->max_frames : fc;
}

uint32_t ov_shared_count(const ov_t *ov) { return count_of(ov->shared); }

int ov_stale(const ov_t *ov) {
    return ld32_acq(ov->shared->base + H_FRAME_COUNT) != ov->seen_shared ||
           ld32_acq(ov->local->base + H_FRAME_COUNT) != ov->seen_local || ov->gen != ov->seen_gen;
}

int ov_rebuild(ov_t *ov, uint32_t *bad) {
    const shmtf_names_t *sn = ov->shared_names, *ln = ov->local_names;
    uint32_t nb = sn->count, nl = ln->count;
    if (nb > ov->shared->max_frames) nb = ov->shared->max_frames;
    if (nl > ov->local->max_frames) nl = ov->local->max_frames;
    ov->seen_gen = ov->gen;
    for (uint32_t L = 1; L <= nl; L++) {
        /* a local frame with a cache (a child here, perhaps emptied since) has a local name */
        frame_info_t fi;
        int gd = frame_read_info(ov->local, L, &fi);
        if (gd != GD_OK) {
            *bad = SHMTF_LOCAL_BASE + L;
            return gd;
        }
        uint32_t S = ntab_find(sn, ln->name[L - 1], ln->len[L - 1]);
        if (S > nb) S = 0;
        ov->l2s[L] = S;
        ov->l2c[L] = S > 0 && fi.kind == KIND_NONE ? S : SHMTF_LOCAL_BASE + L;
    }
    for (uint32_t S = 1; S <= nb; S++) {
        uint32_t L = ntab_find(ln, sn->name[S - 1], sn->len[S - 1]);
        if (L > nl) L = 0;
        ov->s2l[S] = L;
        ov->s2c[S] = L > 0 && ov->l2c[L] == SHMTF_LOCAL_BASE + L ? ov->l2c[L] : S;
    }
    ov->seen_shared = nb;
    ov->seen_local = nl;
    return GD_OK;
}

void ov_bind(const ov_t *ov, walk_ctx_t *ctx, walk_ctx_t *lctx) {
    ctx->ov = lctx;
    ctx->s2c = ov->s2c;
    ctx->l2c = ov->l2c;
    ctx->l2s = ov->l2s;
    ctx->s2c_n = ov->seen_shared + 1;
    ctx->l2c_n = ov->seen_local + 1;
}

uint32_t ov_find(const ov_t *ov, const char *name, size_t len) {
    uint32_t L = ntab_find(ov->local_names, name, len);
    if (L) return ov_canon_local(ov, L);
    uint32_t S = ntab_find(ov->shared_names, name, len);
    return S ? ov_canon_shared(ov, S) : 0;
}

const char *ov_name(const ov_t *ov, uint32_t id, size_t *len) {
    if (id <= SHMTF_LOCAL_BASE) return ntab_get(ov->shared_names, id, len);
    return ntab_get(ov->local_names, id - SHMTF_LOCAL_BASE, len);
}

int ov_born_note(ov_born_t *born, const seg_t *local, uint32_t shared_count) {
    uint32_t fc = count_of(local);
    if (fc <= born->n) return SHMTF_OK;
    if (!born->at && !(born->at = calloc((size_t)local->max_frames + 1, sizeof(uint32_t)))) return SHMTF_E_NO_MEMORY;
    for (uint32_t L = born->n + 1; L <= fc; L++) born->at[L] = shared_count;
    born->n = fc;
    return SHMTF_OK;
}

void ov_born_free(ov_born_t *born) {
    free(born->at);
    born->at = NULL;
    born->n = 0;
}

/* The place of a frame in the Buffer's order: shared frame S at 2S, local frame L just after
 * the born shared frames there were then, local frames in id order among them. */
typedef struct {
    uint64_t key;
    uint32_t id;
} order_t;

static uint64_t order_shared(uint32_t S) { return (uint64_t)2 * S << 32; }
static uint64_t order_local(const ov_t *ov, const ov_born_t *born, uint32_t L) {
    uint32_t b = born->at && L <= born->n ? born->at[L] : ov->seen_shared;
    return ((uint64_t)2 * b + 1) << 32 | L;
}

static int order_cmp(const void *a, const void *b) {
    uint64_t x = ((const order_t *)a)->key, y = ((const order_t *)b)->key;
    return (x > y) - (x < y);
}

uint32_t *ov_order(const ov_t *ov, const ov_born_t *born, uint32_t *n) {
    order_t *o = malloc(((size_t)ov->seen_shared + ov->seen_local + 1) * sizeof *o);
    uint32_t *ids = malloc(((size_t)ov->seen_shared + ov->seen_local + 1) * sizeof *ids);
    if (!o || !ids) {
        free(o);
        free(ids);
        return NULL;
    }
    uint32_t k = 0;
    for (uint32_t S = 1; S <= ov->seen_shared; S++) {
        if (ov->s2c[S] != S) continue;
        uint64_t key = order_shared(S);
        uint32_t L = ov->s2l[S];
        if (L && order_local(ov, born, L) < key) key = order_local(ov, born, L);
        o[k++] = (order_t){key, S};
    }
    for (uint32_t L = 1; L <= ov->seen_local; L++) {
        if (ov->l2c[L] != SHMTF_LOCAL_BASE + L) continue;
        uint64_t key = order_local(ov, born, L);
        uint32_t S = ov->l2s[L];
        if (S && order_shared(S) < key) key = order_shared(S);
        o[k++] = (order_t){key, SHMTF_LOCAL_BASE + L};
    }
    qsort(o, k, sizeof *o, order_cmp);
    for (uint32_t i = 0; i < k; i++) ids[i] = o[i].id;
    free(o);
    *n = k;
    return ids;
}

int ov_all_frames_as_string(const ov_t *ov, const ov_born_t *born, strbuf_t *out) {
    uint32_t n;
    uint32_t *ids = ov_order(ov, born, &n);
    if (!ids) return SHMTF_E_NO_MEMORY;
    walk_ctx_t ctx, lctx;
    walk_ctx_init(&ctx, ov->shared);
    walk_ctx_init(&lctx, ov->local);
    ov_bind(ov, &ctx, &lctx);
    for (uint32_t i = 0; i < n; i++) {
        int64_t stamp;
        uint32_t parent;
        int gd = walk_latest(&ctx, ids[i], &stamp, &parent);
        if (gd == GD_NO_CACHE) continue;
        if (gd != GD_OK) parent = 0;
        size_t a, b;
        const char *name = ov_name(ov, ids[i], &a), *pname = ov_name(ov, parent, &b);
        sb_puts(out, "Frame ");
        sb_putn(out, name, a);
        sb_puts(out, " exists with parent ");
        sb_putn(out, pname, b);
        sb_puts(out, ".\n");
    }
    free(ids);
    return out->oom ? SHMTF_E_NO_MEMORY : SHMTF_OK;
}
