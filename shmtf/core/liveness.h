/*
 * The writer's liveness: alive, stale, closed, superseded or starting, from the header's state
 * word and the age of its heartbeat. The one decision: the C API (shmtf_get_writer_status), and
 * Python's shmtf.reader.health through _core.writer_liveness, both take it from here.
 */
#ifndef SHMTF_LIVENESS_H
#define SHMTF_LIVENESS_H

#include <stdint.h>

#include "segment.h"
#include "shmtf.h" /* enum shmtf_writer_state, SHMTF_WRITER_STALE_NS */

/* One of enum shmtf_writer_state. heartbeat_age_ns: CLOCK_MONOTONIC now minus the header's
 * heartbeat; stale when it exceeds SHMTF_WRITER_STALE_NS (the state word decides first). */
int writer_liveness(uint32_t state, int64_t heartbeat_age_ns);

/* The names of enum shmtf_writer_state, by value ("alive", ...). */
extern const char *const WRITER_LIVENESS_NAMES[SHMTF_WRITER_STARTING + 1];

#endif
