/* tf2's texts (text.h). */
#include "text.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---------------------------------------------------------------- strbuf */

void sb_init(strbuf_t *b) { memset(b, 0, sizeof *b); }
void sb_free(strbuf_t *b) {
    free(b->p);
    sb_init(b);
}

static int sb_reserve(strbuf_t *b, size_t extra) {
    if (b->oom) return -1;
    if (b->len + extra + 1 <= b->cap) return 0;
    size_t cap = b->cap ? b->cap : 128;
    while (cap < b->len + extra + 1) cap *= 2;
    char *p = realloc(b->p, cap);
    if (!p) {
        b->oom = 1;
        return -1;
    }
    b->p = p;
    b->cap = cap;
    return 0;
}

void sb_putn(strbuf_t *b, const char *s, size_t n) {
    if (sb_reserve(b, n) < 0) return;
    memcpy(b->p + b->len, s, n);
    b->len += n;
    b->p[b->len] = '\0';
}

void sb_puts(strbuf_t *b, const char *s) { sb_putn(b, s, strlen(s)); }

void sb_printf(strbuf_t *b, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    char small[256];
    int n = vsnprintf(small, sizeof small, fmt, ap);
    va_end(ap);
    if (n < 0) return;
    if ((size_t)n < sizeof small) {
        sb_putn(b, small, (size_t)n);
        return;
    }
    if (sb_reserve(b, (size_t)n) < 0) return;
    va_start(ap, fmt);
    vsnprintf(b->p + b->len, (size_t)n + 1, fmt, ap);
    va_end(ap);
    b->len += (size_t)n;
}

const char *sb_str(strbuf_t *b) { return b->p && !b->oom ? b->p : ""; }

/* ---------------------------------------------------------------- time text */

double shmtf_tf2_seconds(int64_t ns) {
    /* tf2::durationToSec: nsec = count % 1e9 and sec = (count - nsec) / 1e9, both cast to
     * int32_t (C's % and / truncate towards zero, as std::chrono's do). The int32 casts wrap
     * modulo 2^32 for counts past 2038, as they do in tf2 on every platform ROS runs on. */
    int64_t rem = ns % 1000000000LL;
    int32_t nsec = (int32_t)rem;
    int64_t whole = (ns - rem) / 1000000000LL;
    int32_t sec = (int32_t)(uint32_t)(uint64_t)whole;
    return (double)sec + 1e-9 * (double)nsec;
}

int shmtf_time_text(int64_t ns, char out[SHMTF_TIME_TEXT_MAX]) {
    return snprintf(out, SHMTF_TIME_TEXT_MAX, "%.6f", shmtf_tf2_seconds(ns));
}

/* ---------------------------------------------------------------- messages */

static void put_name(strbuf_t *b, shmtf_names_t *names, uint32_t id) {
    size_t n;
    const char *s = ntab_get(names, id, &n);
    sb_putn(b, s, n);
}

/* A name the tree may not have published when the table was last refreshed. */
static void refresh_for(shmtf_names_t *names, const seg_t *seg, uint32_t id) {
    if (id > names->count) {
        char why[160];
        (void)ntab_refresh(names, seg, why, sizeof why);
    }
}


/* A namer over a segment's name table, refreshed for ids published since its last refresh. */
typedef struct {
    const seg_t *seg;
    shmtf_names_t *names;
} table_namer_t;

static const char *table_name(void *ctx, uint32_t id, size_t *len) {
    table_namer_t *t = ctx;
    refresh_for(t->names, t->seg, id);
    return ntab_get(t->names, id, len);
}

static int table_all_frames(void *ctx, strbuf_t *out) {
    table_namer_t *t = ctx;
    return text_all_frames_as_string(out, t->seg, t->names);
}

static void put_named(strbuf_t *b, const text_namer_t *nm, uint32_t id) {
    size_t n;
    const char *s = nm->name(nm->ctx, id, &n);
    sb_putn(b, s, n);
}

/* A corrupt (GD_CORRUPT) or contended frame's message. */
static int frame_error_named(strbuf_t *b, const text_namer_t *nm, int gd, uint32_t frame) {
    if (gd == GD_CORRUPT) {
        sb_puts(b, "corrupt segment: frame '");
        put_named(b, nm, frame);
        sb_printf(b, "' (id %u) has an index or length out of range", frame);
        return SHMTF_E_CORRUPT;
    }
    sb_puts(b, "frame '");
    put_named(b, nm, frame);
    sb_printf(b,
              "' stayed locked by the writer for %d ms; the writer died in the middle of a write "
              "(a restarted writer replaces the segment)",
              (int)(SHMTF_CONTENDED_NS / 1000000));
    return SHMTF_E_CONTENDED;
}

static const char *plain_name(void *ctx, uint32_t id, size_t *len) { return ntab_get(ctx, id, len); }

int text_frame_error(strbuf_t *b, shmtf_names_t *names, int gd, uint32_t frame) {
    text_namer_t nm = {plain_name, NULL, names};
    return frame_error_named(b, &nm, gd, frame);
}

int text_walk_error(strbuf_t *b, const seg_t *seg, shmtf_names_t *names, const walk_err_t *e,
                    uint32_t target, uint32_t source) {
    table_namer_t t = {seg, names};
    text_namer_t nm = {table_name, table_all_frames, &t};
    return text_walk_error_named(b, &nm, e, target, source);
}

int text_walk_error_named(strbuf_t *b, const text_namer_t *nm, const walk_err_t *e, uint32_t target,
                          uint32_t source) {
    char t0[SHMTF_TIME_TEXT_MAX], t1[SHMTF_TIME_TEXT_MAX];
    switch (e->code) {
    case WALK_LOOP: {
        sb_puts(b, "The tf tree is invalid because it contains a loop.\n");
        strbuf_t all;
        sb_init(&all);
        if (nm->all_frames(nm->ctx, &all) == SHMTF_OK) sb_putn(b, all.p ? all.p : "", all.len);
        sb_free(&all);
        sb_puts(b, "\n");
        return SHMTF_E_LOOKUP;
    }
    case WALK_CONNECTIVITY:
        sb_puts(b, "Could not find a connection between '");
        put_named(b, nm, target);
        sb_puts(b, "' and '");
        put_named(b, nm, source);
        sb_puts(b, "' because they are not part of the same tree.Tf has two or more unconnected trees.");
        return SHMTF_E_CONNECTIVITY;
    case WALK_EXTRAPOLATION:
        shmtf_time_text(e->t0, t0);
        shmtf_time_text(e->t1, t1);
        if (e->gd == GD_EXTRAP_ONLY)
            sb_printf(b, "Lookup would require extrapolation at time %s, but only time %s is in the buffer",
                      t0, t1);
        else if (e->gd == GD_EXTRAP_FUTURE)
            sb_printf(b,
                      "Lookup would require extrapolation into the future.  Requested time %s but the "
                      "latest data is at time %s",
                      t0, t1);
        else if (e->gd == GD_EXTRAP_PAST)
            sb_printf(b,
                      "Lookup would require extrapolation into the past.  Requested time %s but the "
                      "earliest data is at time %s",
                      t0, t1);
        sb_puts(b, ", when looking up transform from frame [");
        put_named(b, nm, source);
        sb_puts(b, "] to frame [");
        put_named(b, nm, target);
        sb_puts(b, "]");
        return SHMTF_E_EXTRAPOLATION;
    case WALK_CORRUPT:
        return frame_error_named(b, nm, GD_CORRUPT, e->frame);
    default:
        return frame_error_named(b, nm, GD_CONTENDED, e->frame);
    }
}

void text_invalid_empty(strbuf_t *b, const char *arg) {
    sb_printf(b, "Invalid argument \"\" passed to %s - in tf2 frame_ids cannot be empty", arg);
}

void text_invalid_slash(strbuf_t *b, const char *name, size_t len, const char *arg) {
    sb_puts(b, "Invalid argument \"");
    sb_putn(b, name, len);
    sb_printf(b, "\" passed to %s - in tf2 frame_ids cannot start with a '/'", arg);
}

void text_unknown_frame(strbuf_t *b, const char *name, size_t len, const char *arg) {
    sb_puts(b, "\"");
    sb_putn(b, name, len);
    sb_printf(b, "\" passed to %s does not exist. ", arg);
}

void text_can_invalid(strbuf_t *b, const char *name, size_t len, const char *arg, const char *why) {
    sb_puts(b, "Invalid frame ID \"");
    sb_putn(b, name, len);
    sb_printf(b, "\" passed to %s - %s", arg, why);
}

/* ---------------------------------------------------------------- dumps */

int text_all_frames_as_string(strbuf_t *b, const seg_t *seg, shmtf_names_t *names) {
    char why[160];
    int rc = ntab_refresh(names, seg, why, sizeof why);
    if (rc != SHMTF_OK) {
        sb_puts(b, why);
        return rc;
    }
    walk_ctx_t ctx;
    walk_ctx_init(&ctx, seg);
    uint32_t fc = names->count;
    for (uint32_t id = 1; id <= fc; id++) {
        int64_t stamp;
        uint32_t parent;
        int gd = frame_latest(&ctx, id, &stamp, &parent);
        if (gd == GD_NO_CACHE) continue;
        if (gd != GD_OK) parent = 0;
        refresh_for(names, seg, parent);
        sb_puts(b, "Frame ");
        put_name(b, names, id);
        sb_puts(b, " exists with parent ");
        put_name(b, names, parent);
        sb_puts(b, ".\n");
    }
    if (b->oom) return SHMTF_E_NO_MEMORY;
    return SHMTF_OK;
}

void text_yaml_entry(strbuf_t *b, const char *name, size_t name_len, const char *parent,
                     size_t parent_len, const char *authority, size_t auth_len, uint32_t kind,
                     uint32_t count, int64_t newest_ns, int64_t oldest_ns) {
    if (kind == KIND_NONE || count == 0) return;
    /* a static cache is timeless: tf2's StaticCache reports stamps 0 and a length of 1 */
    int64_t newest = kind == KIND_STATIC ? 0 : newest_ns, oldest = kind == KIND_STATIC ? 0 : oldest_ns;
    int64_t span = (int64_t)((uint64_t)newest - (uint64_t)oldest);
    double rate = ((double)count * 1e9) / (double)(span > 100000 ? span : 100000);
    char tn[SHMTF_TIME_TEXT_MAX], to[SHMTF_TIME_TEXT_MAX];
    shmtf_time_text(newest, tn);
    shmtf_time_text(oldest, to);
    sb_putn(b, name, name_len);
    sb_puts(b, ": \n  parent: '");
    sb_putn(b, parent, parent_len);
    sb_puts(b, "'\n  broadcaster: '");
    sb_putn(b, authority, auth_len);
    sb_printf(b, "'\n  rate: %.3f\n  most_recent_transform: %s\n  oldest_transform: %s\n", rate, tn, to);
    sb_printf(b, "  buffer_length: %.3f\n", shmtf_tf2_seconds(span));
}

int text_all_frames_as_yaml(strbuf_t *b, const seg_t *seg, shmtf_names_t *names) {
    char why[160];
    int rc = ntab_refresh(names, seg, why, sizeof why);
    if (rc != SHMTF_OK) {
        sb_puts(b, why);
        return rc;
    }
    uint32_t fc = names->count;
    if (fc == 0) {
        sb_puts(b, "[]");
        return SHMTF_OK;
    }
    for (uint32_t id = 1; id <= fc; id++) {
        frame_info_t fi;
        int gd = frame_read_info(seg, id, &fi);
        if (gd != GD_OK) {
            b->len = 0;
            return text_frame_error(b, names, gd, id);
        }
        if (fi.kind == KIND_NONE || fi.count == 0) continue;
        if (!shmtf_utf8_valid(fi.authority, fi.auth_len)) {
            b->len = 0;
            sb_printf(b, "corrupt segment: frame %u has an authority that is not UTF-8", id);
            return SHMTF_E_CORRUPT;
        }
        refresh_for(names, seg, fi.newest.parent);
        size_t nl, pl;
        const char *nm = ntab_get(names, id, &nl);
        const char *pn = ntab_get(names, fi.newest.parent, &pl);
        text_yaml_entry(b, nm, nl, pn, pl, fi.authority, fi.auth_len, fi.kind, fi.count,
                        fi.newest.stamp, fi.oldest.stamp);
    }
    if (b->oom) return SHMTF_E_NO_MEMORY;
    return SHMTF_OK;
}
