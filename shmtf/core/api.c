/*
 * The public C API (shmtf.h) over the core: attaching by name, name checks, and the calls.
 * The lookups themselves are lookup.c's and query.c's, the texts text.c's, so these answers
 * are the Python module's bit for bit.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <inttypes.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "shmtf.h"
#include "liveness.h"
#include "wait.h"
#include "query.h"
#include "timerange.h"
#include "text.h"
#include "trust.h"

#ifndef SHMTF_VERSION_STRING
#define SHMTF_VERSION_STRING "0.0.0"
#endif


#define NAME_CACHE 8 /* a power of two */

struct shmtf_reader {
    char name[SHMTF_SEGMENT_NAME_MAX + 2];
    /* the last names validated, by the caller's pointer (a node passes the same literals again
     * and again); a hit is confirmed by comparing the text, so a reused buffer is safe */
    const char *nc_ptr[NAME_CACHE];
    uint32_t nc_id[NAME_CACHE];
    uint8_t *map;
    size_t size;
    seg_t seg;
    shmtf_names_t names;
    walk_ctx_t ctx;
    batch_plan_t *plan;
    atomic_int plan_busy;
};

/* ---------------------------------------------------------------- errors */

/* initial-exec: one instruction to reach it, not a __tls_get_addr call per access */
static _Thread_local strbuf_t last_error __attribute__((tls_model("initial-exec")));

static int fail_text(int status, strbuf_t *msg) {
    sb_free(&last_error);
    last_error = *msg; /* takes the text */
    sb_init(msg);
    return status;
}

static int fail(int status, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int fail(int status, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    last_error.len = 0;
    sb_puts(&last_error, buf);
    return status;
}

static int ok(void) {
    if (last_error.len) {
        last_error.len = 0;
        last_error.p[0] = '\0';
    }
    return SHMTF_OK;
}

SHMTF_API const char *shmtf_last_error(void) { return sb_str(&last_error); }

SHMTF_API const char *shmtf_status_name(int s) {
    switch (s) {
    case SHMTF_OK: return "OK";
    case SHMTF_E_LOOKUP: return "E_LOOKUP";
    case SHMTF_E_CONNECTIVITY: return "E_CONNECTIVITY";
    case SHMTF_E_EXTRAPOLATION: return "E_EXTRAPOLATION";
    case SHMTF_E_INVALID_ARGUMENT: return "E_INVALID_ARGUMENT";
    case SHMTF_E_TIMEOUT: return "E_TIMEOUT";
    case SHMTF_E_NOT_FOUND: return "E_NOT_FOUND";
    case SHMTF_E_STARTING: return "E_STARTING";
    case SHMTF_E_VERSION: return "E_VERSION";
    case SHMTF_E_CORRUPT: return "E_CORRUPT";
    case SHMTF_E_CONTENDED: return "E_CONTENDED";
    case SHMTF_E_SUPERSEDED: return "E_SUPERSEDED";
    case SHMTF_E_USAGE: return "E_USAGE";
    case SHMTF_E_NO_MEMORY: return "E_NO_MEMORY";
    case SHMTF_E_SYSTEM: return "E_SYSTEM";
    default: return "unknown";
    }
}

SHMTF_API const char *shmtf_exception_name(int s) {
    switch (s) {
    case SHMTF_E_LOOKUP: return "LookupException";
    case SHMTF_E_CONNECTIVITY: return "ConnectivityException";
    case SHMTF_E_EXTRAPOLATION: return "ExtrapolationException";
    case SHMTF_E_INVALID_ARGUMENT: return "InvalidArgumentException";
    case SHMTF_E_TIMEOUT: return "TimeoutException";
    default: return NULL;
    }
}

SHMTF_API const char *shmtf_version(void) { return SHMTF_VERSION_STRING; }
SHMTF_API int shmtf_format_version(void) { return (int)SHMTF_FORMAT_VERSION; }
SHMTF_API void shmtf_free(void *p) { free(p); }

SHMTF_API int shmtf_format_time(int64_t ns, char buf[SHMTF_TIME_TEXT_SIZE]) {
    if (!buf) return fail(SHMTF_E_USAGE, "shmtf_format_time: buf is NULL");
    shmtf_time_text(ns, buf);
    return ok();
}

/* ---------------------------------------------------------------- names of segments */

static int is_space(char c) { return c == ' ' || (c >= '\t' && c <= '\r'); }

/* shmtf.naming.normalize_segment_name: one leading '/', no other slash. */
static int normalize(const char *name, char *out, size_t size) {
    const char *bare = name;
    while (*bare == '/') bare++;
    size_t n = strlen(bare);
    if (n == 0 || strchr(bare, '/') || n > SHMTF_SEGMENT_NAME_MAX)
        return fail(SHMTF_E_USAGE, "invalid segment name '%s': one path component of at most %d bytes", name,
                    SHMTF_SEGMENT_NAME_MAX);
    if (n + 2 > size) return fail(SHMTF_E_USAGE, "segment name buffer too small (%zu bytes)", size);
    out[0] = '/';
    memcpy(out + 1, bare, n + 1);
    return ok();
}

/* The value of an environment variable with surrounding white space removed, into buf. */
static const char *env_stripped(const char *var, char *buf, size_t size) {
    const char *v = getenv(var);
    if (!v) return "";
    while (is_space(*v)) v++;
    size_t n = strlen(v);
    while (n && is_space(v[n - 1])) n--;
    if (n >= size) n = size - 1;
    memcpy(buf, v, n);
    buf[n] = '\0';
    return buf;
}

SHMTF_API int shmtf_default_segment_name(char *buf, size_t size) {
    if (!buf) return fail(SHMTF_E_USAGE, "shmtf_default_segment_name: buf is NULL");
    char tmp[512];
    const char *over = env_stripped("SHMTF_SEGMENT", tmp, sizeof tmp);
    if (*over) return normalize(over, buf, size);
    const char *dom = env_stripped("ROS_DOMAIN_ID", tmp, sizeof tmp);
    if (!*dom) dom = "0";
    for (const char *c = dom; *c; c++)
        if (*c < '0' || *c > '9')
            return fail(SHMTF_E_USAGE, "ROS_DOMAIN_ID must be a non-negative integer, not '%s'", dom);
    while (dom[0] == '0' && dom[1]) dom++; /* int(domain) */
    int n = snprintf(buf, size, "/shmtf_domain_%s", dom);
    if (n < 0 || (size_t)n >= size) return fail(SHMTF_E_USAGE, "segment name buffer too small (%zu bytes)", size);
    return ok();
}

/* ---------------------------------------------------------------- attaching */

static int map_segment(const char *full, uint8_t **map_out, size_t *size_out, seg_t *seg) {
    int fd, err;
    struct stat st;
    char refusal[1024];
    switch (trust_open(full, 0, TRUST_WRITER_ACCOUNT, &fd, &st, refusal, sizeof refusal, &err)) { /* trust.c */
    case TRUST_OK: break;
    case TRUST_ABSENT:
        return fail(SHMTF_E_NOT_FOUND,
                    "no shmtf segment '%s': the shmtf writer is not running (start it with "
                    "`shmtf-writer`, or `systemctl start shmtf-writer`)",
                    full);
    case TRUST_REFUSED: return fail(SHMTF_E_CORRUPT, "%s", refusal);
    default: return fail(SHMTF_E_SYSTEM, "%s", refusal);
    }
    if (st.st_size == 0) {
        close(fd);
        return fail(SHMTF_E_STARTING, "segment '%s' is being created by its writer (size 0)", full);
    }
    size_t size = (size_t)st.st_size;
    void *m = mmap(NULL, size, PROT_READ, MAP_SHARED, fd, 0);
    int e = errno;
    close(fd); /* the mapping keeps the segment */
    if (m == MAP_FAILED)
        return fail(SHMTF_E_SYSTEM, "cannot map segment '%s' (%zu bytes, %.1f MB of address space): %s%s", full, size,
                    (double)size / 1e6, strerror(e),
                    e == ENOMEM ? " (is the address space limited, `ulimit -v`?)" : "");
    uint8_t *base = m;
    if (size < SHMTF_HEADER_SIZE || memcmp(base, SHMTF_MAGIC, SHMTF_MAGIC_LEN) != 0) {
        int blank = 1;
        for (size_t i = 0; i < size && i < SHMTF_HEADER_SIZE; i++) blank &= base[i] == 0;
        munmap(m, size);
        if (blank) return fail(SHMTF_E_STARTING, "segment '%s' is being created by its writer", full);
        return fail(SHMTF_E_CORRUPT,
                    "'%s' is not an shmtf segment (no SHMTFSEG magic): another program owns that name", full);
    }
    uint32_t version = 0;
    const char *why = seg_validate(seg, base, size, &version);
    if (why) {
        munmap(m, size);
        if (why == SEG_ERR_VERSION)
            return fail(SHMTF_E_VERSION, "segment has format version %u; this shmtf reads version %u", version,
                        SHMTF_FORMAT_VERSION);
        return fail(SHMTF_E_CORRUPT, "not a usable shmtf segment: %s", why);
    }
    if (ld32_acq(base + H_STATE) == STATE_SUPERSEDED) {
        munmap(m, size);
        return fail(SHMTF_E_STARTING, "segment '%s' is being replaced by its writer", full);
    }
    *map_out = base;
    *size_out = size;
    return SHMTF_OK;
}

SHMTF_API int shmtf_attach(const char *name, shmtf_reader **out) {
    if (!out) return fail(SHMTF_E_USAGE, "shmtf_attach: out is NULL");
    *out = NULL;
    char full[SHMTF_SEGMENT_NAME_MAX + 2];
    int rc = name ? normalize(name, full, sizeof full) : shmtf_default_segment_name(full, sizeof full);
    if (rc != SHMTF_OK) return rc;
    shmtf_reader *r = calloc(1, sizeof *r);
    if (!r) return fail(SHMTF_E_NO_MEMORY, "out of memory");
    memcpy(r->name, full, strlen(full) + 1);
    rc = map_segment(full, &r->map, &r->size, &r->seg);
    if (rc != SHMTF_OK) {
        free(r);
        return rc;
    }
    ntab_init(&r->names);
    walk_ctx_init(&r->ctx, &r->seg);
    atomic_init(&r->plan_busy, 0);
    char why[160];
    rc = ntab_refresh(&r->names, &r->seg, why, sizeof why);
    if (rc != SHMTF_OK) {
        shmtf_detach(r);
        return fail(rc, "%s", why);
    }
    *out = r;
    return ok();
}

SHMTF_API void shmtf_detach(shmtf_reader *r) {
    if (!r) return;
    ntab_free(&r->names);
    q_plan_free(&r->plan);
    if (r->map) munmap(r->map, r->size);
    free(r);
}

SHMTF_API const char *shmtf_segment_name(const shmtf_reader *r) { return r ? r->name : ""; }

/* Before a call: the reader is usable, on the writer's current segment (re-attached after a
 * writer restart, as Python's Attachment does). */
static int ready(shmtf_reader *r) {
    if (!r) return fail(SHMTF_E_USAGE, "the shmtf_reader is NULL");
    if (ld32(r->seg.base + H_STATE) != STATE_SUPERSEDED) return SHMTF_OK;
    uint8_t *map;
    size_t size;
    seg_t seg;
    int rc = map_segment(r->name, &map, &size, &seg);
    if (rc != SHMTF_OK) {
        char why[600];
        snprintf(why, sizeof why, "%s", shmtf_last_error());
        return fail(SHMTF_E_SUPERSEDED, "the segment was replaced by a newer writer (re-attaching: %s)", why);
    }
    munmap(r->map, r->size);
    r->map = map;
    r->size = size;
    r->seg = seg;
    ntab_free(&r->names);
    ntab_init(&r->names);
    memset(r->nc_ptr, 0, sizeof r->nc_ptr);
    walk_ctx_init(&r->ctx, &r->seg);
    char why[160];
    rc = ntab_refresh(&r->names, &r->seg, why, sizeof why);
    return rc == SHMTF_OK ? SHMTF_OK : fail(rc, "%s", why);
}

/* ---------------------------------------------------------------- frame checks */

/* The id of a name validated and found before at this very pointer (its text compared again:
 * a reused buffer may hold another name now), else 0. */
static inline uint32_t validated_before(const shmtf_reader *r, const char *name) {
    unsigned slot = (unsigned)((uintptr_t)name >> 3) & (NAME_CACHE - 1);
    if (r->nc_ptr[slot] == name && name) {
        uint32_t id = r->nc_id[slot];
        if (strcmp(name, r->names.name[id - 1]) == 0) return id;
    }
    return 0;
}

/* tf2 validateFrameId for lookupTransform: the id, or 0 with the error set in *status. */
static uint32_t validate(shmtf_reader *r, const char *name, const char *arg, int *status) {
    uint32_t known = validated_before(r, name);
    if (known) return known;
    strbuf_t m;
    sb_init(&m);
    if (!name) {
        *status = fail(SHMTF_E_USAGE, "%s is NULL", arg);
        return 0;
    }
    size_t n = strlen(name);
    if (n == 0) {
        text_invalid_empty(&m, arg);
        *status = fail_text(SHMTF_E_INVALID_ARGUMENT, &m);
        return 0;
    }
    if (name[0] == '/') {
        text_invalid_slash(&m, name, n, arg);
        *status = fail_text(SHMTF_E_INVALID_ARGUMENT, &m);
        return 0;
    }
    uint32_t id = ntab_find(&r->names, name, n);
    if (!id) {
        char why[160];
        int rc = ntab_refresh(&r->names, &r->seg, why, sizeof why);
        if (rc != SHMTF_OK) {
            *status = fail(rc, "%s", why);
            return 0;
        }
        id = ntab_find(&r->names, name, n);
    }
    if (!id) {
        text_unknown_frame(&m, name, n, arg);
        *status = fail_text(SHMTF_E_LOOKUP, &m);
        return 0;
    }
    unsigned slot = (unsigned)((uintptr_t)name >> 3) & (NAME_CACHE - 1);
    r->nc_ptr[slot] = name;
    r->nc_id[slot] = id;
    return id;
}

/* canTransform's quiet version: the id, or 0 with tf2's error string set in *status. */
static uint32_t validate_quiet(shmtf_reader *r, const char *name, const char *arg, int *status) {
    if (!name) {
        *status = fail(SHMTF_E_USAGE, "%s is NULL", arg);
        return 0;
    }
    size_t n = strlen(name);
    const char *why = NULL;
    int code = SHMTF_E_INVALID_ARGUMENT;
    uint32_t id = 0;
    if (n == 0) {
        why = TEXT_WHY_EMPTY;
    } else if (name[0] == '/') {
        why = TEXT_WHY_SLASH;
    } else {
        id = ntab_find(&r->names, name, n);
        if (!id) {
            char e[160];
            int rc = ntab_refresh(&r->names, &r->seg, e, sizeof e);
            if (rc != SHMTF_OK) {
                *status = fail(rc, "%s", e);
                return 0;
            }
            id = ntab_find(&r->names, name, n);
        }
        if (!id) {
            why = TEXT_WHY_UNKNOWN;
            code = SHMTF_E_LOOKUP;
        }
    }
    if (why) {
        strbuf_t m;
        sb_init(&m);
        text_can_invalid(&m, name, n, arg, why);
        *status = fail_text(code, &m);
    }
    return id;
}

static uint32_t find_refresh(shmtf_reader *r, const char *name) {
    size_t n = strlen(name);
    uint32_t id = ntab_find(&r->names, name, n);
    if (!id) {
        char why[160];
        (void)ntab_refresh(&r->names, &r->seg, why, sizeof why);
        id = ntab_find(&r->names, name, n);
    }
    return id;
}

static int walk_fail(shmtf_reader *r, const walk_err_t *e, uint32_t target, uint32_t source) {
    strbuf_t m;
    sb_init(&m);
    int code = text_walk_error(&m, &r->seg, &r->names, e, target, source);
    return fail_text(code, &m);
}

static void put(shmtf_transform *out, const xform_t *x, int64_t stamp) {
    memcpy(out->translation, x->t, sizeof out->translation);
    memcpy(out->rotation, x->q, sizeof out->rotation);
    out->stamp_ns = stamp;
}

/* ---------------------------------------------------------------- lookups */

#define ARG_TARGET "lookupTransform argument target_frame"
#define ARG_SOURCE "lookupTransform argument source_frame"
#define ARG_FIXED "lookupTransform argument fixed_frame"

SHMTF_API int shmtf_lookup_transform(shmtf_reader *r, const char *target, const char *source, int64_t time,
                                     shmtf_transform *out) {
    int rc = ready(r);
    if (rc != SHMTF_OK) return rc;
    if (!out || !target || !source) return fail(SHMTF_E_USAGE, "shmtf_lookup_transform: a NULL argument");
    xform_t x;
    /* two names found before under different ids are different names: no strcmp of the two
     * (the table maps a name to one id); otherwise tf2's identity test comes first */
    uint32_t tid = validated_before(r, target), sid = validated_before(r, source);
    if (!tid || !sid || tid == sid) {
        if (strcmp(target, source) == 0) {
            xform_identity(&x);
            walk_ctx_t ctx;
            walk_ctx_init(&ctx, &r->seg);
            put(out, &x, q_identity_time(&ctx, time ? 0 : find_refresh(r, target), time));
            return ok();
        }
        if (!tid && !(tid = validate(r, target, ARG_TARGET, &rc))) return rc;
        if (!sid && !(sid = validate(r, source, ARG_SOURCE, &rc))) return rc;
    }
    walk_ctx_refresh(&r->ctx);
    int64_t stamp;
    walk_err_t err;
    if (shmtf_lookup(&r->ctx, tid, sid, time, &x, &stamp, &err) != WALK_OK) return walk_fail(r, &err, tid, sid);
    put(out, &x, stamp);
    return ok();
}

SHMTF_API int shmtf_lookup_transform_full(shmtf_reader *r, const char *target, int64_t tt, const char *source,
                                          int64_t st, const char *fixed, shmtf_transform *out) {
    int rc = ready(r);
    if (rc != SHMTF_OK) return rc;
    if (!out) return fail(SHMTF_E_USAGE, "shmtf_lookup_transform_full: out is NULL");
    uint32_t tid, sid, fid;
    if (!(tid = validate(r, target, ARG_TARGET, &rc)) || !(sid = validate(r, source, ARG_SOURCE, &rc)) ||
        !(fid = validate(r, fixed, ARG_FIXED, &rc)))
        return rc;
    walk_ctx_t ctx;
    walk_ctx_init(&ctx, &r->seg);
    xform_t x;
    int64_t stamp;
    q_err_t e;
    if (q_lookup_full(&ctx, tid, tt, sid, st, fid, strcmp(fixed, source) == 0, strcmp(target, fixed) == 0, &x,
                      &stamp, &e) != WALK_OK)
        return walk_fail(r, &e.err, e.target, e.source);
    put(out, &x, stamp);
    return ok();
}

/* tf2 canTransformInternal for two valid ids. */
static int can_walk(shmtf_reader *r, uint32_t tid, uint32_t sid, int64_t time) {
    if (tid == sid) return ok();
    walk_ctx_t ctx;
    walk_ctx_init(&ctx, &r->seg);
    ctx.contended_ns = r->ctx.contended_ns; /* a waiting call's bound (shmtf_wait_for_transform) */
    xform_t x;
    int64_t t_out;
    walk_err_t err;
    if (shmtf_lookup(&ctx, tid, sid, time, &x, &t_out, &err) == WALK_OK) return ok();
    return walk_fail(r, &err, tid, sid);
}

SHMTF_API int shmtf_can_transform(shmtf_reader *r, const char *target, const char *source, int64_t time) {
    int rc = ready(r);
    if (rc != SHMTF_OK) return rc;
    if (!target || !source) return fail(SHMTF_E_USAGE, "shmtf_can_transform: a NULL frame");
    if (strcmp(target, source) == 0) return ok();
    uint32_t tid = validate_quiet(r, target, "canTransform argument target_frame", &rc);
    if (!tid) return rc;
    uint32_t sid = validate_quiet(r, source, "canTransform argument source_frame", &rc);
    if (!sid) return rc;
    return can_walk(r, tid, sid, time);
}

SHMTF_API int shmtf_can_transform_full(shmtf_reader *r, const char *target, int64_t tt, const char *source,
                                       int64_t st, const char *fixed) {
    int rc = ready(r);
    if (rc != SHMTF_OK) return rc;
    uint32_t tid, sid, fid;
    if (!(tid = validate_quiet(r, target, "canTransform argument target_frame", &rc)) ||
        !(sid = validate_quiet(r, source, "canTransform argument source_frame", &rc)) ||
        !(fid = validate_quiet(r, fixed, "canTransform argument fixed_frame", &rc)))
        return rc;
    rc = can_walk(r, tid, fid, tt);
    if (rc != SHMTF_OK) return rc;
    return can_walk(r, fid, sid, st);
}

/* ---------------------------------------------------------------- batches */

static int many(shmtf_reader *r, const char *target, const char *source, const int64_t *stamps, size_t ns,
                size_t n, int mode, double *oa, double *ob) {
    int rc = ready(r);
    if (rc != SHMTF_OK) return rc;
    if (!target || !source || (ns && !stamps) || (n && (!oa || !ob)))
        return fail(SHMTF_E_USAGE, "%s: a NULL argument", mode ? "shmtf_transform_points" : "shmtf_lookup_many");
    if (mode == 1 && ns != 1 && ns != n)
        return fail(SHMTF_E_USAGE, "stamps_ns must hold one stamp or one per point");
    int identity = strcmp(target, source) == 0;
    uint32_t tid = 0, sid = 0;
    if (!identity) {
        if (!(tid = validate(r, target, ARG_TARGET, &rc))) return rc;
        if (!(sid = validate(r, source, ARG_SOURCE, &rc))) return rc;
    }
    walk_err_t err;
    int batched;
    ptrdiff_t out_of_range;
    walk_ctx_t ctx;
    walk_ctx_init(&ctx, &r->seg);
    if (q_many(&ctx, &r->plan, &r->plan_busy, identity, tid, sid, stamps, ns, n, mode, oa, ob, &err,
               &batched, &out_of_range) >= 0)
        return walk_fail(r, &err, tid, sid);
    if (out_of_range >= 0)
        return fail(SHMTF_E_INVALID_ARGUMENT, "Invalid argument stamps_ns[%td] %" PRId64 " passed to lookupTransform - %s",
                    out_of_range, stamps[out_of_range], STAMP_RANGE_TEXT);
    return ok();
}

SHMTF_API int shmtf_lookup_many(shmtf_reader *r, const char *target, const char *source, const int64_t *stamps,
                                size_t n, double *translations, double *rotations) {
    return many(r, target, source, stamps, n, n, 0, translations, rotations);
}

SHMTF_API int shmtf_transform_points(shmtf_reader *r, const char *target, const char *source,
                                     const int64_t *stamps, size_t n_stamps, const double *points, size_t n,
                                     double *out) {
    return many(r, target, source, stamps, n_stamps, n, 1, (double *)points, out);
}

/* ---------------------------------------------------------------- the tree */

SHMTF_API int shmtf_frame_count(shmtf_reader *r, size_t *n) {
    int rc = ready(r);
    if (rc != SHMTF_OK) return rc;
    if (!n) return fail(SHMTF_E_USAGE, "shmtf_frame_count: n is NULL");
    char why[160];
    rc = ntab_refresh(&r->names, &r->seg, why, sizeof why);
    if (rc != SHMTF_OK) return fail(rc, "%s", why);
    *n = r->names.count;
    return ok();
}

SHMTF_API int shmtf_frames(shmtf_reader *r, shmtf_frame_info *frames, size_t cap, size_t *n) {
    int rc = shmtf_frame_count(r, n);
    if (rc != SHMTF_OK) return rc;
    if (cap && !frames) return fail(SHMTF_E_USAGE, "shmtf_frames: frames is NULL");
    size_t fill = *n < cap ? *n : cap;
    for (size_t i = 0; i < fill; i++) {
        uint32_t id = (uint32_t)i + 1;
        frame_info_t fi;
        strbuf_t m;
        sb_init(&m);
        int code = q_frame_info(&r->seg, &r->names, id, &fi, &m);
        if (code != SHMTF_OK) return fail_text(code, &m);
        shmtf_frame_info *f = &frames[i];
        f->name = ntab_get(&r->names, id, NULL);
        f->parent = fi.count ? ntab_get(&r->names, fi.newest.parent, NULL) : NULL;
        f->kind = (int)fi.kind;
        f->count = fi.count;
        f->newest_ns = fi.newest.stamp;
        f->oldest_ns = fi.oldest.stamp;
        memcpy(f->authority, fi.authority, fi.auth_len);
        f->authority[fi.auth_len] = '\0';
        f->inserts = fi.inserts;
    }
    return ok();
}

static int text_out(shmtf_reader *r, char **text, int yaml) {
    int rc = ready(r);
    if (rc != SHMTF_OK) return rc;
    if (!text) return fail(SHMTF_E_USAGE, "text is NULL");
    *text = NULL;
    strbuf_t b;
    sb_init(&b);
    rc = yaml ? text_all_frames_as_yaml(&b, &r->seg, &r->names) : text_all_frames_as_string(&b, &r->seg, &r->names);
    if (rc != SHMTF_OK) return fail_text(rc, &b);
    if (b.oom) {
        sb_free(&b);
        return fail(SHMTF_E_NO_MEMORY, "out of memory");
    }
    *text = b.p ? b.p : calloc(1, 1);
    if (!*text) return fail(SHMTF_E_NO_MEMORY, "out of memory");
    return ok();
}

SHMTF_API int shmtf_all_frames_as_string(shmtf_reader *r, char **text) { return text_out(r, text, 0); }
SHMTF_API int shmtf_all_frames_as_yaml(shmtf_reader *r, char **text) { return text_out(r, text, 1); }

/* ---------------------------------------------------------------- the writer */

SHMTF_API const char *shmtf_writer_state_name(int s) {
    return s >= 0 && s <= SHMTF_WRITER_STARTING ? WRITER_LIVENESS_NAMES[s] : "unknown";
}

SHMTF_API int shmtf_get_writer_status(shmtf_reader *r, shmtf_writer_status *out) {
    if (!r || !out) return fail(SHMTF_E_USAGE, "shmtf_get_writer_status: a NULL argument");
    const uint8_t *b = r->seg.base;
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    int64_t now = (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
    int64_t age = now - (int64_t)ld64_acq(b + H_HEARTBEAT_NS);
    if (age < 0) age = 0;
    out->state = writer_liveness(ld32_acq(b + H_STATE), age);
    out->pid = ld32(b + H_WRITER_PID);
    out->heartbeat_age_s = (double)age / 1e9;
    out->writer_time_ns = (int64_t)ld64(b + H_WRITER_TIME_NS);
    out->clock_kind = ld32(b + H_CLOCK_KIND);
    out->incarnation = r->seg.incarnation;
    out->frame_count = ld32_acq(b + H_FRAME_COUNT);
    out->stored = ld64(b + H_STORED);
    out->overwritten = ld64(b + H_OVERWRITTEN);
    out->clears = ld64(b + H_CLEARS);
    out->messages = ld64(b + H_MESSAGES);
    out->rejected = 0;
    for (int i = 1; i < SHMTF_N_REASONS; i++) out->rejected += ld64(b + H_REJECTED + 8 * i);
    return ok();
}

/* ---------------------------------------------------------------- waiting for new data */

struct shmtf_waiter {
    uint8_t *header; /* a mapping of its own of the segment's header page (mremap of r's) */
};

SHMTF_API int shmtf_waiter_open(const shmtf_reader *r, shmtf_waiter **out) {
    if (!r || !out) return fail(SHMTF_E_USAGE, "shmtf_waiter_open: a NULL argument");
    *out = NULL;
    shmtf_waiter *w = calloc(1, sizeof *w);
    if (!w) return fail(SHMTF_E_NO_MEMORY, "out of memory");
    /* old_size 0: a second mapping of the same shared pages, independent of r's (Linux) */
    void *m = mremap(r->map, 0, SHMTF_HEADER_SIZE, MREMAP_MAYMOVE);
    if (m == MAP_FAILED) {
        int e = errno;
        free(w);
        return fail(SHMTF_E_SYSTEM, "cannot map the segment's header for waiting: %s", strerror(e));
    }
    w->header = m;
    *out = w;
    return ok();
}

SHMTF_API void shmtf_waiter_close(shmtf_waiter *w) {
    if (!w) return;
    munmap(w->header, SHMTF_HEADER_SIZE);
    free(w);
}

SHMTF_API uint32_t shmtf_waiter_word(const shmtf_waiter *w) { return w ? ld32_acq(w->header + H_NOTIFY) : 0; }

SHMTF_API int shmtf_waiter_superseded(const shmtf_waiter *w) {
    return w && ld32_acq(w->header + H_STATE) == STATE_SUPERSEDED;
}

SHMTF_API void shmtf_deadline_start(shmtf_deadline *d, int64_t timeout_ns) {
    if (d) deadline_start(d, timeout_ns);
}

SHMTF_API int shmtf_deadline_expired(shmtf_deadline *d, const shmtf_waiter *w) {
    return !d || deadline_expired(d, w ? w->header : NULL);
}

SHMTF_API int shmtf_wait(const shmtf_waiter *w, uint32_t last, const shmtf_deadline *d) {
    int64_t ns = d ? deadline_left_ns(d) : 0;
    if (!w) {
        struct timespec ts = {0, ns < 1000000 ? (long)ns : 1000000L};
        nanosleep(&ts, NULL);
        return 1;
    }
    int rc = notify_wait(w->header, last, ns < WAIT_SLICE_NS ? ns : WAIT_SLICE_NS);
    return rc == 1;
}

SHMTF_API int shmtf_wait_for_transform(shmtf_reader *r, const char *target, const char *source, int64_t time,
                                       int64_t timeout_ns) {
    if (timeout_ns <= 0) return shmtf_can_transform(r, target, source, time);
    shmtf_deadline d;
    deadline_start(&d, timeout_ns);
    int64_t contended = r->ctx.contended_ns; /* a frame left mid-write: waited out within the timeout */
    r->ctx.contended_ns = timeout_ns < SHMTF_CONTENDED_NS ? timeout_ns : SHMTF_CONTENDED_NS;
    int rc = shmtf_can_transform(r, target, source, time);
    if (rc == SHMTF_OK || rc == SHMTF_E_USAGE) {
        r->ctx.contended_ns = contended;
        return rc;
    }
    shmtf_waiter *w = NULL;
    for (;;) {
        if (!w || shmtf_waiter_superseded(w)) { /* first, or the reader re-attached */
            shmtf_waiter_close(w);
            w = NULL;
            if (shmtf_waiter_open(r, &w) != SHMTF_OK) break;
        }
        uint32_t last = shmtf_waiter_word(w);
        int64_t left = deadline_left_ns(&d);
        r->ctx.contended_ns = left > 0 && left < SHMTF_CONTENDED_NS ? left : SHMTF_CONTENDED_NS;
        rc = shmtf_can_transform(r, target, source, time);
        if (rc == SHMTF_OK || rc == SHMTF_E_USAGE || shmtf_deadline_expired(&d, w)) break;
        shmtf_wait(w, last, &d); /* leaves the failure's text in place */
    }
    r->ctx.contended_ns = contended;
    shmtf_waiter_close(w);
    return rc;
}
