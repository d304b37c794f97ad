/* A reader's frame name table (names.h). */
#include "names.h"

#include <stdio.h>
#include <stdlib.h>

#include "shmtf.h"

static uint32_t hash_bytes(const char *s, size_t n) {
    uint32_t h = 2166136261u; /* FNV-1a */
    for (size_t i = 0; i < n; i++) h = (h ^ (uint8_t)s[i]) * 16777619u;
    return h;
}

void ntab_init(shmtf_names_t *t) { memset(t, 0, sizeof *t); }

void ntab_free(shmtf_names_t *t) {
    for (uint32_t i = 0; i < t->count; i++) free(t->name[i]);
    free(t->name);
    free(t->len);
    free(t->slot);
    ntab_init(t);
}

int shmtf_utf8_valid(const char *str, size_t n) {
    const uint8_t *s = (const uint8_t *)str;
    size_t i = 0;
    while (i < n) {
        uint8_t c = s[i];
        if (c < 0x80) {
            i++;
            continue;
        }
        size_t k;
        uint32_t cp, min;
        if (c >= 0xC2 && c <= 0xDF) {
            k = 1, cp = c & 0x1F, min = 0x80;
        } else if (c >= 0xE0 && c <= 0xEF) {
            k = 2, cp = c & 0x0F, min = 0x800;
        } else if (c >= 0xF0 && c <= 0xF4) {
            k = 3, cp = c & 0x07, min = 0x10000;
        } else {
            return 0;
        }
        if (n - i <= k) return 0;
        for (size_t j = 1; j <= k; j++) {
            if ((s[i + j] & 0xC0) != 0x80) return 0;
            cp = (cp << 6) | (s[i + j] & 0x3F);
        }
        if (cp < min || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return 0;
        i += k + 1;
    }
    return 1;
}

static int grow(shmtf_names_t *t, uint32_t need) {
    if (need <= t->cap) return 0;
    uint32_t cap = t->cap ? t->cap : 16;
    while (cap < need) cap *= 2;
    char **nm = realloc(t->name, sizeof *nm * cap);
    if (!nm) return -1;
    t->name = nm;
    uint32_t *ln = realloc(t->len, sizeof *ln * cap);
    if (!ln) return -1;
    t->len = ln;
    /* the hash holds at most half its slots */
    uint32_t hsize = 32;
    while (hsize < 2 * cap) hsize *= 2;
    uint32_t *slot = calloc(hsize, sizeof *slot);
    if (!slot) return -1;
    free(t->slot);
    t->slot = slot;
    t->hmask = hsize - 1;
    t->cap = cap;
    for (uint32_t id = 1; id <= t->count; id++) {
        uint32_t h = hash_bytes(t->name[id - 1], t->len[id - 1]) & t->hmask;
        while (t->slot[h]) h = (h + 1) & t->hmask;
        t->slot[h] = id;
    }
    return 0;
}

int ntab_refresh(shmtf_names_t *t, const seg_t *seg, char *why, size_t why_len) {
    uint32_t fc = ld32_acq(seg->base + H_FRAME_COUNT);
    if (fc > seg->max_frames) {
        snprintf(why, why_len, "corrupt segment: frame count %u exceeds the capacity %u", fc,
                 seg->max_frames);
        return SHMTF_E_CORRUPT;
    }
    if (fc <= t->count) return SHMTF_OK;
    if (grow(t, fc) < 0) {
        snprintf(why, why_len, "out of memory");
        return SHMTF_E_NO_MEMORY;
    }
    for (uint32_t id = t->count + 1; id <= fc; id++) {
        const uint8_t *fr = seg_frame(seg, id - 1);
        uint32_t n = ld32(fr + F_NAME_LEN);
        if (n > seg->name_capacity) {
            snprintf(why, why_len,
                     "corrupt segment: frame %u has a name length of %u bytes (capacity %u)", id, n,
                     seg->name_capacity);
            return SHMTF_E_CORRUPT;
        }
        char *s = malloc((size_t)n + 1);
        if (!s) {
            snprintf(why, why_len, "out of memory");
            return SHMTF_E_NO_MEMORY;
        }
        for (uint32_t i = 0; i < n; i++)
            s[i] = (char)atomic_load_explicit((_Atomic uint8_t *)(fr + F_NAME + i),
                                              memory_order_relaxed);
        s[n] = '\0';
        if (!shmtf_utf8_valid(s, n)) {
            free(s);
            snprintf(why, why_len, "corrupt segment: frame %u has a name that is not UTF-8", id);
            return SHMTF_E_CORRUPT;
        }
        t->name[id - 1] = s;
        t->len[id - 1] = n;
        t->count = id;
        uint32_t h = hash_bytes(s, n) & t->hmask;
        while (t->slot[h]) h = (h + 1) & t->hmask;
        t->slot[h] = id;
    }
    return SHMTF_OK;
}

uint32_t ntab_find(const shmtf_names_t *t, const char *name, size_t len) {
    if (!t->slot) return 0;
    for (uint32_t h = hash_bytes(name, len) & t->hmask;; h = (h + 1) & t->hmask) {
        uint32_t id = t->slot[h];
        if (!id) return 0;
        if (t->len[id - 1] == len && memcmp(t->name[id - 1], name, len) == 0) return id;
    }
}

const char *ntab_get(const shmtf_names_t *t, uint32_t id, size_t *len) {
    const char *s = id == 0 ? "NO_PARENT" : id <= t->count ? t->name[id - 1] : "?";
    if (len) *len = id && id <= t->count ? t->len[id - 1] : strlen(s);
    return s;
}
