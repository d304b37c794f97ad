/*
 * tf2's texts, built once in C for every language: the time text, the error messages of
 * lookups and canTransform, allFramesAsString and allFramesAsYAML.
 *
 * Every text that prints a tf2 time goes through shmtf_time_text, so Python, C and C++
 * print the same bytes as tf2's displayTimePoint / durationToSec.
 */
#ifndef SHMTF_TEXT_H
#define SHMTF_TEXT_H

#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include "lookup.h"
#include "names.h"
#include "shmtf.h" /* the status codes */

/* A growable string; `oom` is set (and the text left short) if an allocation failed. */
typedef struct {
    char *p;
    size_t len, cap;
    int oom;
} strbuf_t;

void sb_init(strbuf_t *b);
void sb_free(strbuf_t *b);
void sb_putn(strbuf_t *b, const char *s, size_t n);
void sb_puts(strbuf_t *b, const char *s);
void sb_printf(strbuf_t *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* The text, NUL-terminated ("" when empty); owned by the buffer. */
const char *sb_str(strbuf_t *b);

/* tf2::durationToSec: whole seconds (as tf2's int32) plus 1e-9 * the nanoseconds left, both
 * parts split by integer arithmetic (no float fmod: at epoch-scale stamps a double cannot
 * hold the nanoseconds). */
double shmtf_tf2_seconds(int64_t ns);
/* tf2::displayTimePoint: "%.6f" of shmtf_tf2_seconds. Returns the text's length. */
#define SHMTF_TIME_TEXT_MAX 48
int shmtf_time_text(int64_t ns, char out[SHMTF_TIME_TEXT_MAX]);

/* The message and status of a failed walk between target and source (ids). */
/* Where a message's frame names come from: `name` gives frame `id`'s name (not NUL-terminated
 * necessarily; *len its length), `all_frames` appends allFramesAsString (for a loop's message).
 * A Buffer with local transforms names frames of two segments through it. */
typedef struct {
    const char *(*name)(void *ctx, uint32_t id, size_t *len);
    int (*all_frames)(void *ctx, strbuf_t *out);
    void *ctx;
} text_namer_t;

/* text_walk_error with names from a namer. */
int text_walk_error_named(strbuf_t *b, const text_namer_t *nm, const walk_err_t *e, uint32_t target,
                          uint32_t source);

int text_walk_error(strbuf_t *b, const seg_t *seg, shmtf_names_t *names, const walk_err_t *e,
                    uint32_t target, uint32_t source);

/* lookupTransform's frame checks (tf2 validateFrameId): the message for `name` (len bytes)
 * passed to `arg`, e.g. "lookupTransform argument target_frame". */
void text_invalid_empty(strbuf_t *b, const char *arg);
void text_invalid_slash(strbuf_t *b, const char *name, size_t len, const char *arg);
void text_unknown_frame(strbuf_t *b, const char *name, size_t len, const char *arg);
/* canTransform's version of the same checks: what tf2 puts into its error string. */
void text_can_invalid(strbuf_t *b, const char *name, size_t len, const char *arg, const char *why);
#define TEXT_WHY_EMPTY "in tf2 frame_ids cannot be empty"
#define TEXT_WHY_SLASH "in tf2 frame_ids cannot start with a '/'"
#define TEXT_WHY_UNKNOWN "frame does not exist"

/* tf2 allFramesAsString / allFramesAsYAML of the segment. Return SHMTF_OK or an error
 * status with its message in `b` (the text is then discarded). */
int text_all_frames_as_string(strbuf_t *b, const seg_t *seg, shmtf_names_t *names);
int text_all_frames_as_yaml(strbuf_t *b, const seg_t *seg, shmtf_names_t *names);

/* One frame's entry of allFramesAsYAML. kind is KIND_DYNAMIC or KIND_STATIC; a frame of
 * kind KIND_NONE or with count 0 has no entry (nothing is written). */
void text_yaml_entry(strbuf_t *b, const char *name, size_t name_len, const char *parent,
                     size_t parent_len, const char *authority, size_t auth_len, uint32_t kind,
                     uint32_t count, int64_t newest_ns, int64_t oldest_ns);

/* Corrupt / contended frame messages (also used for inspection reads). */
int text_frame_error(strbuf_t *b, shmtf_names_t *names, int gd, uint32_t frame);

#endif
