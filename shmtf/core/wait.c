/* Waiting for new data: the notify word's futex and the deadline (wait.h). */
#define _GNU_SOURCE
#include "wait.h"

#include <errno.h>
#include <linux/futex.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

int notify_wait(const uint8_t *base, uint32_t last, int64_t timeout_ns) {
    const _Atomic uint32_t *word = (const _Atomic uint32_t *)(const void *)(base + H_NOTIFY);
    if (atomic_load_explicit(word, memory_order_acquire) != last) return 0;
    struct timespec ts, *tp = NULL;
    if (timeout_ns >= 0) {
        ts.tv_sec = (time_t)(timeout_ns / 1000000000);
        ts.tv_nsec = (long)(timeout_ns % 1000000000);
        tp = &ts;
    }
    /* FUTEX_WAIT (not _PRIVATE): the writer is another process. The kernel compares the word
     * with `last` atomically with going to sleep, so a store between our load and the wait is
     * never missed. */
    long rc = syscall(SYS_futex, (const uint32_t *)(const void *)word, FUTEX_WAIT, last, tp, NULL, 0);
    if (rc == 0) return 0;
    if (errno == EAGAIN || errno == EINTR) return 0;
    if (errno == ETIMEDOUT) return 1;
    return -1;
}

static int64_t mono_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

void deadline_start(wait_deadline_t *d, int64_t timeout_ns) {
    d->timeout_ns = timeout_ns;
    d->elapsed_ns = 0;
    d->mono_ns = mono_now();
    d->sim_ns = 0;
    d->on_sim = 0;
}

int deadline_expired(wait_deadline_t *d, const uint8_t *base) {
    int64_t mono = mono_now();
    int sim = 0;
    int64_t writer_ns = 0;
    if (base && ld32(base + H_CLOCK_KIND) == CLOCK_KIND_SIM &&
        mono - (int64_t)ld64_acq(base + H_HEARTBEAT_NS) <= SHMTF_WRITER_STALE_NS) {
        sim = 1;
        writer_ns = (int64_t)ld64(base + H_WRITER_TIME_NS);
    }
    if (sim) {
        if (d->on_sim && writer_ns > d->sim_ns) d->elapsed_ns += writer_ns - d->sim_ns;
        d->sim_ns = writer_ns;
        d->on_sim = 1;
    } else {
        d->elapsed_ns += mono - d->mono_ns;
        d->on_sim = 0;
    }
    d->mono_ns = mono;
    return d->elapsed_ns >= d->timeout_ns;
}

int64_t deadline_left_ns(const wait_deadline_t *d) {
    int64_t left = d->timeout_ns - d->elapsed_ns;
    return left > 0 ? left : 0;
}
