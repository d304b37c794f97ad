/* The writer's liveness (liveness.h). */
#include "liveness.h"

const char *const WRITER_LIVENESS_NAMES[SHMTF_WRITER_STARTING + 1] = {"alive", "stale", "closed", "superseded",
                                                                      "starting"};

int writer_liveness(uint32_t state, int64_t heartbeat_age_ns) {
    if (state == STATE_SUPERSEDED) return SHMTF_WRITER_SUPERSEDED;
    if (state == STATE_CLOSED) return SHMTF_WRITER_CLOSED;
    if (state == STATE_INITIALIZING) return SHMTF_WRITER_STARTING;
    return heartbeat_age_ns > SHMTF_WRITER_STALE_NS ? SHMTF_WRITER_STALE : SHMTF_WRITER_ALIVE;
}
