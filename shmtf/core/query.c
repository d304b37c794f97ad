/* Lookups by frame id (query.h). */
#include "query.h"
#include "timerange.h"

#include <stdlib.h>

int64_t q_identity_time(walk_ctx_t *ctx, uint32_t id, int64_t time) {
    if (time != 0 || id == 0) return time;
    uint32_t parent;
    int64_t latest;
    return walk_latest(ctx, id, &latest, &parent) == GD_OK ? latest : time;
}

int q_lookup_full(walk_ctx_t *ctx, uint32_t tid, int64_t tt, uint32_t sid, int64_t st, uint32_t fid,
                  int source_is_fixed, int target_is_fixed, xform_t *out, int64_t *stamp, q_err_t *e) {
    xform_t a, b;
    int64_t ta, tb;
    if (source_is_fixed) {
        xform_identity(&a);
    } else if (shmtf_lookup(ctx, fid, sid, st, &a, &ta, &e->err) != WALK_OK) {
        e->target = fid;
        e->source = sid;
        return e->err.code;
    }
    if (target_is_fixed) {
        xform_identity(&b);
        tb = q_identity_time(ctx, tid, tt);
    } else if (shmtf_lookup(ctx, tid, fid, tt, &b, &tb, &e->err) != WALK_OK) {
        e->target = tid;
        e->source = fid;
        return e->err.code;
    }
    (void)ta;
    xform_compose(&b, &a, out);
    *stamp = tb;
    return WALK_OK;
}

void q_plan_free(batch_plan_t **plan) {
    if (*plan) {
        batch_plan_free(*plan);
        free(*plan);
        *plan = NULL;
    }
}

ptrdiff_t q_many(walk_ctx_t *ctx, batch_plan_t **kept, atomic_int *plan_busy, int identity,
                 uint32_t tid, uint32_t sid, const int64_t *stamps, size_t ns, size_t n, int mode,
                 double *oa, double *ob, walk_err_t *err, int *batched, ptrdiff_t *out_of_range) {
    err->code = WALK_OK;
    *out_of_range = -1;
    size_t done = 0; /* stamps the batch kernel answered */
    size_t steps = mode ? n : ns;
    /* Many stamps: walk the chain once for the whole batch when its shape cannot change. */
    if (!identity && ns >= BATCH_MIN_STAMPS) {
        int64_t tmin, tmax;
        int sorted;
        int zero = batch_scan(stamps, ns, &tmin, &tmax, &sorted);
        zero |= !stamp_in_range(tmin) || !stamp_in_range(tmax); /* the per-stamp loop says which */
        int mine = !atomic_exchange_explicit(plan_busy, 1, memory_order_acquire);
        batch_plan_t *plan = mine ? *kept : NULL;
        if (!plan && (plan = malloc(sizeof *plan)) != NULL) {
            batch_plan_init(plan);
            if (mine) *kept = plan;
        }
        if (plan && !zero && batch_plan(ctx, tid, sid, tmin, tmax, ns, plan)) {
            batch_run(plan, stamps, ns, sorted, mode, mode ? NULL : oa, mode ? NULL : ob,
                      mode ? oa : NULL, mode ? ob : NULL);
            done = steps;
        }
        if (mine) {
            if (plan) batch_plan_trim(plan, BATCH_KEEP_BYTES);
            atomic_store_explicit(plan_busy, 0, memory_order_release);
        } else if (plan) {
            batch_plan_free(plan);
            free(plan);
        }
    }
    *batched = done > 0;
    xform_t x;
    int64_t t_out, prev = 0;
    int have_prev = 0;
    for (size_t i = done; i < steps; i++) {
        int64_t stamp = stamps[ns == 1 ? 0 : i];
        if (!have_prev || stamp != prev) {
            if (!stamp_in_range(stamp)) {
                *out_of_range = (ptrdiff_t)(ns == 1 ? 0 : i);
                return -1;
            }
            if (identity) {
                xform_identity(&x);
            } else if (shmtf_lookup(ctx, tid, sid, stamp, &x, &t_out, err) != WALK_OK) {
                return (ptrdiff_t)i;
            }
            prev = stamp;
            have_prev = 1;
        }
        if (mode == 0) {
            memcpy(oa + 3 * i, x.t, sizeof x.t);
            memcpy(ob + 4 * i, x.q, sizeof x.q);
        } else {
            xform_apply(&x, oa + 3 * i, ob + 3 * i);
        }
    }
    return -1;
}

int q_frame_info(const seg_t *seg, shmtf_names_t *names, uint32_t id, frame_info_t *fi, strbuf_t *err) {
    int gd = frame_read_info(seg, id, fi);
    if (gd != GD_OK) return text_frame_error(err, names, gd, id);
    if (!shmtf_utf8_valid(fi->authority, fi->auth_len)) {
        sb_printf(err, "corrupt segment: frame %u has an authority that is not UTF-8", id);
        return SHMTF_E_CORRUPT;
    }
    if (fi->kind != KIND_NONE && fi->count && fi->newest.parent > names->count) {
        char why[160];
        (void)ntab_refresh(names, seg, why, sizeof why);
    }
    return SHMTF_OK;
}
