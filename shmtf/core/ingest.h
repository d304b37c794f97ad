/*
 * The writer's per-message path, shared by the Python entry point (_core.Writer.ingest_cdr) and
 * the C take loop (shmtf._rclloop): parse one serialized tf2_msgs/msg/TFMessage with
 * cdr_parse_tfmessage, store every transform with store_set, count the message, and wake the
 * readers that wait on the header's notify word.
 */
#ifndef SHMTF_INGEST_H
#define SHMTF_INGEST_H

#include "store.h"

/* H_NOTIFY, the header word readers FUTEX_WAIT on, is segment.h's (format v2, docs/format.md). */

/* Called for every transform that was refused (not for duplicates, which tf2 drops silently);
 * `t` is the parsed transform (its strings point into the message). */
typedef void (*ingest_reject_fn)(void *ctx, int reason, uint32_t all_reasons, const tf_in_t *t);

/*
 * Store every transform of one serialized TFMessage. Returns how many were stored, or -1 for a
 * malformed message (counted as TF_MALFORMED_MESSAGE, *why says what is wrong). The message is
 * counted in the header either way. Wakes waiting readers when store_set moved the notify word
 * (docs/format.md, "Notify word").
 */
long ingest_cdr_message(store_t *st, const uint8_t *buf, size_t len, int is_static, const char *authority,
                        size_t auth_len, uint64_t now_ns, ingest_reject_fn on_reject, void *ctx, const char **why);

/* The store changed the segment: FUTEX_WAKE every waiter (non-private: the readers are other
 * processes). store_set and store_clear have already incremented H_NOTIFY (release, seg_notify),
 * so this only wakes. */
void ingest_notify(store_t *st);
/* H_NOTIFY += 1 (release), then wake, on any mapped segment: for changes the store does not make
 * (the writer's state word; a predecessor marked superseded). */
void notify_bump(uint8_t *base);

/* A reader's wait for the word: wait.h (notify_wait). */

#endif
