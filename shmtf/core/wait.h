/*
 * Waiting for new data, for every reader: the sleep on the segment's notify word (H_NOTIFY,
 * docs/format.md, "Notify word") and the deadline a wait is bounded by, measured on the
 * writer's ROS time as a tf2_ros timeout is on the node's clock. Python's reader
 * (_core.Reader.wait_notify) and the C API (shmtf_wait, shmtf_deadline_*) use these.
 */
#ifndef SHMTF_WAIT_H
#define SHMTF_WAIT_H

#include <stdint.h>

#include "segment.h"
#include "shmtf.h" /* shmtf_deadline, SHMTF_WRITER_STALE_NS */

/* The longest one wait sleeps before its caller checks again anyway: a deadline on the
 * writer's sim clock, a writer replaced, a writer that does not bump the word. */
#define WAIT_SLICE_NS 50000000LL

/* A reader's wait for the notify word to move from `last` (FUTEX_WAIT through a read-only
 * mapping works: the kernel only reads the word). Returns 0 when woken or the word already
 * differs, 1 on timeout, -1 on error (errno). `timeout_ns` < 0: no timeout. */
int notify_wait(const uint8_t *base, uint32_t last, int64_t timeout_ns);

/* A timeout accumulated check by check in whichever base applies at each: the writer's sim
 * clock while it is on sim time and alive (a paused simulation pauses the timeout; a clock
 * that jumps back does not extend it), CLOCK_MONOTONIC otherwise. */
typedef shmtf_deadline wait_deadline_t; /* the C API's, fields as there */

void deadline_start(wait_deadline_t *d, int64_t timeout_ns);
/* Account for the time since the last call, on the clock of the segment at `base` (NULL: no
 * segment, CLOCK_MONOTONIC); 1 when the timeout has passed. */
int deadline_expired(wait_deadline_t *d, const uint8_t *base);
/* What is left of the timeout (a bound for one sleep, not a deadline), >= 0. */
int64_t deadline_left_ns(const wait_deadline_t *d);

#endif
