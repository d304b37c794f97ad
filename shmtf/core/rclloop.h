/*
 * What the files of shmtf._rclloop (the writer's /tf take loop in C, over rcl) share: the
 * loop's object and its parts. rclloop.c has the design; nothing here is public.
 *
 *   rclloop.c             the Python type Loop (init, start, stop, stats, the beat) and the module
 *   rclloop_take.c        the thread: the takes (events or wait mode), the store, the heartbeat
 *   rclloop_publishers.c  the publisher table: a message's publisher GID -> its node's name
 *   rclloop_rejects.c     the ring of refused transforms that Python drains to log them
 */
#ifndef SHMTF_RCLLOOP_H
#define SHMTF_RCLLOOP_H

#define PY_SSIZE_T_CLEAN
#ifndef _GNU_SOURCE
#define _GNU_SOURCE /* pthread_timedjoin_np */
#endif
#include <Python.h>
#include <errno.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <rcl/error_handling.h>
#include <rcl/graph.h>
#include <rcl/rcl.h>
#include <rcl/subscription.h>
#include <rcl/wait.h>
#include <rmw/serialized_message.h>
#include <rmw/topic_endpoint_info_array.h>

#include "writer_api.h"

#pragma GCC visibility push(hidden) /* internal: calls between the files are direct */

#define MAX_SUBS 4
#define MAX_PUBLISHERS 256
#define REJECT_RING 64
#define MAX_UNKNOWN 16
#define RETRY_FIRST_NS 1000000LL    /* an unknown publisher: query the graph again after 1 ms, */
#define RETRY_MAX_NS 1000000000LL   /* doubling up to 1 s (a publisher with no ROS node) */
#define MAX_HELD 32                 /* static messages held for their publisher's name */
#define HOLD_NS 1000000000LL        /* ... at most this long */
#define HELD_PASS_NS 2000000LL      /* the thread's pass while any is held */
#define REJECT_NAME_KEEP 128 /* a refused transform's frame names keep this many bytes, NUL included, for the log */

typedef struct {
    uint8_t gid[RMW_GID_STORAGE_SIZE];
    char name[SHMTF_AUTHORITY_CAPACITY];
    size_t len;
} publisher_t;

/* A GID not (yet) in the graph's table, and when to query the graph for it again. */
typedef struct {
    uint8_t gid[RMW_GID_STORAGE_SIZE];
    int64_t next_ns, delay_ns;
} unknown_t;

/* A static message held until its publisher's GID has a name in the graph (or HOLD_NS). */
typedef struct {
    uint8_t gid[RMW_GID_STORAGE_SIZE];
    int s;
    uint8_t *data;
    size_t len;
    int64_t until_ns;
} held_t;

typedef struct {
    int reason;
    uint32_t all;
    char child[REJECT_NAME_KEEP], parent[REJECT_NAME_KEEP];
    size_t child_len, parent_len; /* as received (may exceed what is kept) */
    char why[96];
} reject_rec_t;

struct LoopObject;

/* One subscription's taking state: its mutex serialises takes (callback and sweep). */
typedef struct {
    struct LoopObject *L;
    int s;
    pthread_mutex_t mu;
    rcl_serialized_message_t msg;
    _Atomic uint64_t busy_since; /* CLOCK_MONOTONIC start of the running take, 0 when idle */
} sub_ctx_t;

typedef struct LoopObject {
    PyObject_HEAD
    /* held for the loop's life */
    PyObject *writer; /* _core.Writer */
    PyObject *keep;   /* the Python handles (tuple), so their rcl objects outlive the thread */
    const shmtf_writer_api_t *api;
    rcl_context_t *context;
    rcl_node_t *node;
    rcl_guard_condition_t *guard;
    rcl_subscription_t *subs[MAX_SUBS];
    int is_static[MAX_SUBS];
    char topic[MAX_SUBS][256];
    int nsubs;
    int64_t wait_ns, stall_ns;
    int take_limit;
    sub_ctx_t sc[MAX_SUBS];
    atomic_int mode;  /* 0 not yet chosen, 1 events, 2 wait */
    /* the heartbeat written by the thread (0: Python writes it) */
    _Atomic int64_t beat_ns, watchdog_ns;
    _Atomic uint64_t checkin_ns, beats, withheld;
    /* thread */
    pthread_t thread;
    int started, joined;
    atomic_int stop, running;
    _Atomic uint64_t last_pass_ns;
    _Atomic uint64_t taken, stored, malformed, take_errors, unknown, refreshes, passes;
    char error[1200];
    atomic_int has_error;
    /* authorities: changed by takers under `auth_mu` (callbacks of two subscriptions may run at
     * once); the table is also read by Python under `mu` */
    pthread_mutex_t auth_mu;
    pthread_mutex_t mu;
    publisher_t pubs[MAX_PUBLISHERS];
    int npubs;
    unknown_t unknown_gids[MAX_UNKNOWN]; /* under auth_mu */
    int nunknown;
    /* static messages held for their publisher's name, oldest first, under `held_mu` (taken
     * before the writer's lock, never inside `auth_mu`) */
    pthread_mutex_t held_mu;
    held_t held[MAX_HELD];
    int nheld;
    _Atomic int held_any;
    _Atomic uint64_t held_total;
    /* rejections, drained by Python under `mu` */
    reject_rec_t rejects[REJECT_RING];
    int rj_head, rj_count;
    uint64_t rj_dropped[SHMTF_N_REASONS]; /* by reason: records not kept (Python counts them) */
} LoopObject;

static inline uint64_t now_mono(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* rclloop_publishers.c */
/* The authority of a message from `gid` into `out` (empty when unknown), for any taker. */
void authority_into(LoopObject *L, const uint8_t *gid, publisher_t *out);
/* Replace the table with the graph's current publishers of every subscribed topic. */
void refresh_publishers(LoopObject *L);
PyObject *loop_publishers(LoopObject *L, PyObject *unused);

/* rclloop_rejects.c */
/* ingest_reject_fn (ingest.h): record a refused transform; ctx is the loop. */
void on_reject(void *ctx, int reason, uint32_t all, const tf_in_t *t);
/* Record a malformed message (why: the parser's reason). */
void on_malformed(LoopObject *L, size_t len, const char *why);
PyObject *loop_take_rejections(LoopObject *L, PyObject *unused);

/* rclloop_take.c */
/* The thread's body (pthread_create); ends when L->stop is set. */
void *loop_main(void *arg);

#pragma GCC visibility pop

#endif
