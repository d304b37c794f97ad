/*
 * A parser for serialized tf2_msgs/msg/TFMessage (OMG CDR / XCDR1, as Fast DDS
 * writes it for ROS 2), so the writer stores transforms without building a
 * Python message per transform. Every length and offset is checked against
 * the buffer; a malformed message is refused whole, as a deserializer would.
 */
#include <stdlib.h>
#include <string.h>

#include "store.h"

typedef struct {
    const uint8_t *p; /* start of the CDR body (after the encapsulation header) */
    size_t len, pos;
    int swap;
    const char *why;
} cdr_t;

static int align(cdr_t *c, size_t n) {
    size_t pos = (c->pos + n - 1) / n * n;
    if (pos > c->len) {
        c->why = "truncated (alignment padding past the end)";
        return 0;
    }
    c->pos = pos;
    return 1;
}

static int u32(cdr_t *c, uint32_t *v) {
    if (!align(c, 4) || c->len - c->pos < 4) {
        if (!c->why) c->why = "truncated (integer past the end)";
        return 0;
    }
    uint32_t x;
    memcpy(&x, c->p + c->pos, 4);
    *v = c->swap ? __builtin_bswap32(x) : x;
    c->pos += 4;
    return 1;
}

static int f64(cdr_t *c, double *v) {
    if (!align(c, 8) || c->len - c->pos < 8) {
        if (!c->why) c->why = "truncated (double past the end)";
        return 0;
    }
    uint64_t x;
    memcpy(&x, c->p + c->pos, 8);
    if (c->swap) x = __builtin_bswap64(x);
    memcpy(v, &x, 8);
    c->pos += 8;
    return 1;
}

static int string(cdr_t *c, const char **s, size_t *n) {
    uint32_t len;
    if (!u32(c, &len)) return 0;
    if (len == 0) { /* some encoders write 0 for an empty string */
        *s = "";
        *n = 0;
        return 1;
    }
    if (len > c->len - c->pos) {
        c->why = "string length past the end of the message";
        return 0;
    }
    const char *str = (const char *)c->p + c->pos;
    if (str[len - 1] != '\0') {
        c->why = "string is not NUL-terminated";
        return 0;
    }
    *s = str;
    *n = len - 1; /* all of it: an embedded NUL stays in the name, and store_set refuses it */
    c->pos += len;
    return 1;
}

long cdr_parse_tfmessage(const uint8_t *buf, size_t len, tf_in_t **out, const char **why) {
    *out = NULL;
    if (len < 4) {
        *why = "shorter than the encapsulation header";
        return -1;
    }
    /* encapsulation: 0x00 0x00 = CDR big-endian, 0x00 0x01 = CDR little-endian */
    if (buf[0] != 0 || (buf[1] != 0 && buf[1] != 1)) {
        *why = "unknown CDR encapsulation";
        return -1;
    }
    cdr_t c = {.p = buf + 4, .len = len - 4, .pos = 0, .swap = (buf[1] == 0), .why = NULL};
    uint32_t n;
    if (!u32(&c, &n)) {
        *why = c.why;
        return -1;
    }
    /* each element needs at least 4+4 (stamp) + 4+4 (two strings) + 7*8 (doubles) bytes */
    if (n > (c.len - c.pos) / 72) {
        *why = "sequence length larger than the message";
        return -1;
    }
    tf_in_t *v = n ? malloc((size_t)n * sizeof *v) : NULL;
    if (n && !v) {
        *why = "out of memory";
        return -1;
    }
    for (uint32_t i = 0; i < n; i++) {
        uint32_t sec, nsec;
        tf_in_t *t = &v[i];
        if (!u32(&c, &sec) || !u32(&c, &nsec) || !string(&c, &t->parent, &t->parent_len) ||
            !string(&c, &t->child, &t->child_len))
            goto bad;
        for (int k = 0; k < 3; k++)
            if (!f64(&c, &t->t[k])) goto bad;
        for (int k = 0; k < 4; k++)
            if (!f64(&c, &t->q[k])) goto bad;
        t->stamp = (int64_t)(int32_t)sec * 1000000000LL + (int64_t)nsec;
    }
    *out = v;
    return (long)n;
bad:
    free(v);
    *why = c.why;
    return -1;
}
