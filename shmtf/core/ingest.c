/* The writer's per-message path and the notify word (see ingest.h). */
#define _GNU_SOURCE
#include "ingest.h"

#include <errno.h>
#include <limits.h>
#include <linux/futex.h>
#include <stdlib.h>
#include <sys/syscall.h>
#include <unistd.h>

long ingest_cdr_message(store_t *st, const uint8_t *buf, size_t len, int is_static, const char *authority,
                        size_t auth_len, uint64_t now_ns, ingest_reject_fn on_reject, void *ctx, const char **why) {
    tf_in_t *v = NULL;
    long n = cdr_parse_tfmessage(buf, len, &v, why);
    uint8_t *b = st->seg.base;
    st64(b + H_MESSAGES, ld64(b + H_MESSAGES) + 1);
    if (n < 0) {
        store_count(st, R_MALFORMED_MESSAGE);
        return -1;
    }
    long stored = 0;
    uint32_t word = ld32(b + H_NOTIFY);
    for (long i = 0; i < n; i++) {
        uint32_t all = 0;
        int reason = store_set(st, &v[i], is_static, authority, auth_len, now_ns, &all);
        if (reason == R_STORED) stored++;
        else if (reason != R_DUPLICATE && on_reject) on_reject(ctx, reason, all, &v[i]);
    }
    free(v);
    if (ld32(b + H_NOTIFY) != word) ingest_notify(st); /* store_set moved the word: wake */
    return stored;
}

static void notify_wake(uint8_t *base) {
    syscall(SYS_futex, (uint32_t *)(void *)(base + H_NOTIFY), FUTEX_WAKE, INT_MAX, NULL, NULL, 0);
}

void ingest_notify(store_t *st) { notify_wake(st->seg.base); }

void notify_bump(uint8_t *base) {
    _Atomic uint32_t *word = (_Atomic uint32_t *)(void *)(base + H_NOTIFY);
    atomic_fetch_add_explicit(word, 1u, memory_order_release);
    notify_wake(base);
}
