/*
 * A reader's table of frame names: id -> name and name -> id, copied out of the segment.
 *
 * Names are written once, before the frame count that publishes them, and never change,
 * so the table only grows: ntab_refresh copies the names of frames published since the
 * last call, checking each length and that each is UTF-8 (a corrupt segment is reported,
 * never trusted). Not thread-safe: one table per reader, used under its owner's lock.
 */
#ifndef SHMTF_NAMES_H
#define SHMTF_NAMES_H

#include <stddef.h>
#include <stdint.h>

#include "segment.h"

typedef struct {
    uint32_t count; /* names held: ids 1..count */
    uint32_t cap;
    char **name;    /* [id - 1]: NUL-terminated copy */
    uint32_t *len;  /* [id - 1]: length in bytes */
    uint32_t *slot; /* open addressing: id, 0 = empty; hmask + 1 entries */
    uint32_t hmask;
} shmtf_names_t;

void ntab_init(shmtf_names_t *t);
void ntab_free(shmtf_names_t *t);

/* Copy the names of newly published frames. Returns 0, or a status (SHMTF_E_CORRUPT with a
 * message in why, SHMTF_E_NO_MEMORY) leaving the names read so far in the table. */
int ntab_refresh(shmtf_names_t *t, const seg_t *seg, char *why, size_t why_len);

/* Id of a name among those held (0 if not held: refresh and ask again). */
uint32_t ntab_find(const shmtf_names_t *t, const char *name, size_t len);

/* Name of an id: "NO_PARENT" for 0 (tf2's name for it), "?" for an id not held. */
const char *ntab_get(const shmtf_names_t *t, uint32_t id, size_t *len);

/* Whether bytes are valid UTF-8 (as Python's strict decoder rules). */
int shmtf_utf8_valid(const char *s, size_t n);

#endif
