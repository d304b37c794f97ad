/*
 * What shmtf._core lends to shmtf._rclloop (through a capsule), so that the C take loop stores
 * into the same _core.Writer as Python does, serialised with it by the writer's mutex, without
 * linking a second copy of the store.
 */
#ifndef SHMTF_WRITER_API_H
#define SHMTF_WRITER_API_H

#include "ingest.h"

#define SHMTF_WRITER_API_CAPSULE "shmtf._core.writer_api"
#define SHMTF_WRITER_API_VERSION 2u

typedef struct {
    unsigned version;
    /* Lock a _core.Writer (a PyObject *, held by the caller; no GIL needed) and return its
     * store, or NULL (unlocked) when the writer has been released. */
    store_t *(*lock)(void *writer);
    void (*unlock)(void *writer);
    long (*ingest)(store_t *st, const uint8_t *buf, size_t len, int is_static, const char *authority,
                   size_t auth_len, uint64_t now_ns, ingest_reject_fn on_reject, void *ctx, const char **why);
    uint64_t (*mono_ns)(void);
    /* Write the writer's ROS time, its clock kind (CLOCK_KIND_*) and the heartbeat (the
     * caller holds the lock, as for ingest). */
    void (*heartbeat)(store_t *st, int64_t ros_now_ns, uint32_t clock_kind);
} shmtf_writer_api_t;

#endif
