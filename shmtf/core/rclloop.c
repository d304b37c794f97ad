/*
 * shmtf._rclloop: the writer's /tf take loop in C, over rcl.
 *
 * The Python writer node creates the /tf and /tf_static subscriptions with rclpy (so the graph,
 * remappings, QoS and parameters are rclpy's) and hands their rcl handles (the `pointer` of
 * rclpy's internal handle objects, rclpy 7.1) to a Loop. No Python runs per message, and nothing
 * here takes the GIL.
 *
 * Two ways to take, chosen at start:
 *  - "events" (where the rmw supports it, as rmw_fastrtps does): an on-new-message callback on
 *    each subscription (rcl_subscription_set_on_new_message_callback) takes, parses and stores
 *    what is queued right there, on the middleware's receive thread. A message then costs no
 *    hand-over to another thread: no wake-up, no wait set, one context switch less per message,
 *    and it is visible in the segment as soon as DDS has delivered it. The Loop's own thread is
 *    a supervisor that takes nothing: it watches the callbacks and, when asked, writes the
 *    heartbeat. (It must not take: Fast DDS calls the callback holding its reader's mutex, so
 *    a second taker with a lock of ours would make the two lock orders cross.)
 *  - "wait": the Loop's thread waits on the subscriptions and a guard condition (rcl_wait) and
 *    takes what each wake-up finds.
 * Either way a message is taken serialized (rcl_take_serialized_message) and stored with the
 * core's ingest path (cdr_parse_tfmessage + store_set, through _core's writer_api capsule, under
 * the _core.Writer's mutex). Takes from one subscription are serialised (by the rmw's lock in
 * the events mode, by there being one taker in the wait mode, and by a mutex of ours in both).
 *
 * Authority: each message's rmw_message_info_t.publisher_gid is matched against the publishers
 * of the two topics in the ROS graph (rcl_get_publishers_info_by_topic: endpoint GID -> node),
 * and the node's fully qualified name is stored as the transforms' authority, as tf2 records the
 * broadcaster. The table is refreshed when a GID is not in it (then with a backoff while it stays
 * unknown, see authority_of); a message from a GID still unknown gets the empty authority. A
 * static message from such a GID is held instead (a one-shot static is sent once, as its node
 * starts, before the graph names the node, and would keep the empty authority for good): it is
 * stored when the GID is named, or after HOLD_NS without a name, from the thread's pass. Static
 * messages behind a held one are held too, so statics are stored in the order they came.
 *
 * Health: the thread writes the monotonic time of every pass (it comes round at least every
 * wait_ns); Python reads it and withholds the heartbeat when the loop is dead or stuck. In the
 * events mode a callback notes when it started, and a pass reports the start of the oldest
 * callback still running instead of its own time, so a callback stuck in a store goes stale
 * exactly as a stuck take thread does. With set_beat(period), the thread itself writes the heartbeat (system time) at
 * that period, but only while Python's own timer has checked in (checkin()) within the watchdog:
 * the beat then stands for both the C side and a live Python executor, without the executor
 * having to wake at the heartbeat's rate. Refused transforms go into a small ring that Python
 * drains to log them (rate-limited there).
 */
#define PY_SSIZE_T_CLEAN
#define _GNU_SOURCE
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

#define MAX_SUBS 4
#define MAX_PUBLISHERS 256
#define REJECT_RING 64
#define MAX_UNKNOWN 16
#define RETRY_FIRST_NS 1000000LL    /* an unknown publisher: query the graph again after 1 ms, */
#define RETRY_MAX_NS 1000000000LL   /* doubling up to 1 s (a publisher with no ROS node) */
#define NAME_MAX_LEN 128
#define MAX_HELD 32                 /* static messages held for their publisher's name */
#define HOLD_NS 1000000000LL        /* ... at most this long */
#define HELD_PASS_NS 2000000LL      /* the thread's pass while any is held */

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
    char child[NAME_MAX_LEN], parent[NAME_MAX_LEN];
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

static uint64_t now_mono(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static void set_error(LoopObject *L, const char *what) {
    snprintf(L->error, sizeof L->error, "%s: %s", what, rcl_get_error_string().str);
    rcl_reset_error();
    atomic_store(&L->has_error, 1);
}

/* ---------------------------------------------------------------- authorities */

static void full_name(char *out, size_t *len, const char *ns, const char *name) {
    int n;
    if (!ns || !*ns || strcmp(ns, "/") == 0) n = snprintf(out, SHMTF_AUTHORITY_CAPACITY, "/%s", name ? name : "");
    else n = snprintf(out, SHMTF_AUTHORITY_CAPACITY, "%s/%s", ns, name ? name : "");
    if (n < 0) n = 0;
    *len = (size_t)n < SHMTF_AUTHORITY_CAPACITY ? (size_t)n : SHMTF_AUTHORITY_CAPACITY - 1;
}

/* Replace the table with the graph's current publishers of every subscribed topic. */
static void refresh_publishers(LoopObject *L) {
    publisher_t fresh[MAX_PUBLISHERS];
    int n = 0;
    rcutils_allocator_t alloc = rcutils_get_default_allocator();
    for (int s = 0; s < L->nsubs; s++) {
        rcl_topic_endpoint_info_array_t arr = rmw_get_zero_initialized_topic_endpoint_info_array();
        if (rcl_get_publishers_info_by_topic(L->node, &alloc, L->topic[s], false, &arr) != RCL_RET_OK) {
            rcl_reset_error();
            continue;
        }
        for (size_t i = 0; i < arr.size && n < MAX_PUBLISHERS; i++) {
            /* Fast DDS knows an endpoint before its node's name (which comes with the
             * participant's ros_discovery_info): such an entry is left out, so that the GID
             * stays unknown and is looked up again. */
            const char *nn = arr.info_array[i].node_name;
            if (!nn || !*nn || strcmp(nn, "_NODE_NAME_UNKNOWN_") == 0) continue;
            memcpy(fresh[n].gid, arr.info_array[i].endpoint_gid, RMW_GID_STORAGE_SIZE);
            full_name(fresh[n].name, &fresh[n].len, arr.info_array[i].node_namespace, arr.info_array[i].node_name);
            n++;
        }
        if (rmw_topic_endpoint_info_array_fini(&arr, &alloc) != RMW_RET_OK) rcutils_reset_error();
    }
    pthread_mutex_lock(&L->mu);
    memcpy(L->pubs, fresh, (size_t)n * sizeof fresh[0]);
    L->npubs = n;
    pthread_mutex_unlock(&L->mu);
    atomic_fetch_add(&L->refreshes, 1);
}

static const publisher_t *find_publisher(LoopObject *L, const uint8_t *gid) {
    for (int i = 0; i < L->npubs; i++)
        if (memcmp(L->pubs[i].gid, gid, RMW_GID_STORAGE_SIZE) == 0) return &L->pubs[i];
    return NULL;
}

/* The authority of a message from `gid` (NULL: unknown), copied into `out`. Under auth_mu.
 * A GID not in the table makes the loop query the graph again at once, then, while it stays
 * unknown, after 1 ms, 2 ms, 4 ms ... up to every second: Fast DDS announces a node's name a
 * little after its endpoints, and a DDS publisher that is no ROS node never gets one. */
static const publisher_t *authority_of(LoopObject *L, const uint8_t *gid) {
    const publisher_t *p = find_publisher(L, gid);
    if (p) return p;
    int64_t now = (int64_t)now_mono();
    int u = 0;
    while (u < L->nunknown && memcmp(L->unknown_gids[u].gid, gid, RMW_GID_STORAGE_SIZE) != 0) u++;
    if (u == L->nunknown) { /* a new one (the table is small: the oldest makes room) */
        if (L->nunknown == MAX_UNKNOWN) {
            memmove(&L->unknown_gids[0], &L->unknown_gids[1], (MAX_UNKNOWN - 1) * sizeof L->unknown_gids[0]);
            L->nunknown--;
            u = L->nunknown;
        }
        memcpy(L->unknown_gids[u].gid, gid, RMW_GID_STORAGE_SIZE);
        L->unknown_gids[u].next_ns = now;
        L->unknown_gids[u].delay_ns = RETRY_FIRST_NS;
        L->nunknown++;
    }
    unknown_t *k = &L->unknown_gids[u];
    if (now >= k->next_ns) {
        refresh_publishers(L);
        p = find_publisher(L, gid);
        if (p) { /* known now: forget it here */
            memmove(k, k + 1, (size_t)(L->nunknown - u - 1) * sizeof *k);
            L->nunknown--;
            return p;
        }
        k->next_ns = now + k->delay_ns;
        k->delay_ns = k->delay_ns * 2 < RETRY_MAX_NS ? k->delay_ns * 2 : RETRY_MAX_NS;
    }
    atomic_fetch_add(&L->unknown, 1);
    return NULL;
}

/* The authority of a message from `gid` into `out` (empty when unknown), for any taker. */
static void authority_into(LoopObject *L, const uint8_t *gid, publisher_t *out) {
    pthread_mutex_lock(&L->auth_mu);
    const publisher_t *p = authority_of(L, gid);
    if (p) *out = *p;
    else out->len = 0;
    pthread_mutex_unlock(&L->auth_mu);
}

/* ---------------------------------------------------------------- rejections */

static void keep_name(char *out, const char *s, size_t n) {
    size_t k = n < NAME_MAX_LEN - 1 ? n : NAME_MAX_LEN - 1;
    memcpy(out, s, k);
    out[k] = '\0';
}

/* A slot for a refusal of `reason`, with `mu` held; NULL (mutex released, the refusal counted in
 * rj_dropped) when the ring is full and already holds one of that reason. A full ring makes room
 * for a reason it does not hold by dropping the oldest record of a reason it holds twice or more
 * (there are far fewer reasons than slots), so that every reason that occurred reaches the log
 * with one record in detail and the count of the others. */
static reject_rec_t *reject_slot(LoopObject *L, int reason) {
    pthread_mutex_lock(&L->mu);
    int r_ok = reason >= 0 && reason < SHMTF_N_REASONS;
    if (L->rj_count == REJECT_RING) {
        int seen[SHMTF_N_REASONS] = {0};
        for (int i = 0; i < L->rj_count; i++) {
            int k = L->rejects[(L->rj_head + i) % REJECT_RING].reason;
            if (k >= 0 && k < SHMTF_N_REASONS) seen[k]++;
        }
        int victim = -1;
        if (r_ok && !seen[reason])
            for (int i = 0; i < L->rj_count && victim < 0; i++) {
                int k = L->rejects[(L->rj_head + i) % REJECT_RING].reason;
                if (k < 0 || k >= SHMTF_N_REASONS || seen[k] > 1) victim = i;
            }
        if (victim < 0) {
            if (r_ok) L->rj_dropped[reason]++;
            pthread_mutex_unlock(&L->mu);
            return NULL;
        }
        int k = L->rejects[(L->rj_head + victim) % REJECT_RING].reason;
        if (k >= 0 && k < SHMTF_N_REASONS) L->rj_dropped[k]++;
        for (int i = victim; i + 1 < L->rj_count; i++) /* close the gap, oldest first */
            L->rejects[(L->rj_head + i) % REJECT_RING] = L->rejects[(L->rj_head + i + 1) % REJECT_RING];
        L->rj_count--;
    }
    reject_rec_t *r = &L->rejects[(L->rj_head + L->rj_count) % REJECT_RING];
    L->rj_count++;
    memset(r, 0, sizeof *r);
    return r; /* caller fills it and unlocks */
}

static void on_reject(void *ctx, int reason, uint32_t all, const tf_in_t *t) {
    LoopObject *L = ctx;
    reject_rec_t *r = reject_slot(L, reason);
    if (!r) return;
    r->reason = reason;
    r->all = all;
    keep_name(r->child, t->child, t->child_len);
    keep_name(r->parent, t->parent, t->parent_len);
    r->child_len = t->child_len;
    r->parent_len = t->parent_len;
    pthread_mutex_unlock(&L->mu);
}

static void on_malformed(LoopObject *L, size_t len, const char *why) {
    reject_rec_t *r = reject_slot(L, R_MALFORMED_MESSAGE);
    if (!r) return;
    r->reason = R_MALFORMED_MESSAGE;
    snprintf(r->why, sizeof r->why, "malformed TFMessage (%zu bytes): %s", len, why ? why : "?");
    pthread_mutex_unlock(&L->mu);
}

/* ---------------------------------------------------------------- the thread */

/* Parse and store one serialized message of subscription s with the authority p. */
static void store_message(LoopObject *L, int s, const uint8_t *buf, size_t len, const publisher_t *p) {
    store_t *st = L->api->lock(L->writer);
    if (!st) return; /* released: the writer is shutting down */
    const char *why = NULL;
    long n = L->api->ingest(st, buf, len, L->is_static[s], p->len ? p->name : "", p->len, L->api->mono_ns(),
                            on_reject, L, &why);
    L->api->unlock(L->writer);
    if (n < 0) {
        atomic_fetch_add(&L->malformed, 1);
        on_malformed(L, len, why);
    } else {
        atomic_fetch_add(&L->stored, (uint64_t)n);
    }
}

/* Store the held messages, oldest first, that are due: named by now, past HOLD_NS, or all with
 * `all` (shutdown, a full hold). Under held_mu. Stops at the first one still waiting, so that the
 * statics keep their order. */
static void release_held(LoopObject *L, int all) {
    int done = 0;
    int64_t now = (int64_t)now_mono();
    while (done < L->nheld) {
        held_t *h = &L->held[done];
        publisher_t p;
        authority_into(L, h->gid, &p);
        if (!p.len && !all && now < h->until_ns) break;
        store_message(L, h->s, h->data, h->len, &p);
        free(h->data);
        done++;
    }
    if (done) {
        memmove(&L->held[0], &L->held[done], (size_t)(L->nheld - done) * sizeof L->held[0]);
        L->nheld -= done;
    }
    atomic_store(&L->held_any, L->nheld > 0);
}

static void handle(LoopObject *L, int s, const rcl_serialized_message_t *msg, const rmw_message_info_t *info) {
    publisher_t p;
    authority_into(L, info->publisher_gid.data, &p);
    if (!L->is_static[s]) {
        store_message(L, s, msg->buffer, msg->buffer_length, &p);
        return;
    }
    pthread_mutex_lock(&L->held_mu);
    if (L->nheld) release_held(L, 0);
    if (p.len == 0 || L->nheld) { /* no name yet, or behind one that waits for its name: hold it */
        if (L->nheld == MAX_HELD) release_held(L, 1);
        uint8_t *copy = malloc(msg->buffer_length ? msg->buffer_length : 1);
        if (copy) {
            memcpy(copy, msg->buffer, msg->buffer_length);
            held_t *h = &L->held[L->nheld++];
            memcpy(h->gid, info->publisher_gid.data, RMW_GID_STORAGE_SIZE);
            h->s = s;
            h->data = copy;
            h->len = msg->buffer_length;
            h->until_ns = (int64_t)now_mono() + HOLD_NS;
            atomic_store(&L->held_any, 1);
            atomic_fetch_add(&L->held_total, 1);
            pthread_mutex_unlock(&L->held_mu);
            return;
        }
        release_held(L, 1); /* no memory: keep the order, lose the name */
    }
    store_message(L, s, msg->buffer, msg->buffer_length, &p);
    pthread_mutex_unlock(&L->held_mu);
}

/* Take and store what is queued on subscription s, at most `limit` messages (<0: all). */
static void drain(LoopObject *L, int s, int limit) {
    sub_ctx_t *c = &L->sc[s];
    pthread_mutex_lock(&c->mu);
    atomic_store(&c->busy_since, now_mono());
    for (int k = 0; (limit < 0 || k < limit) && !atomic_load(&L->stop); k++) {
        rmw_message_info_t info = rmw_get_zero_initialized_message_info();
        rcl_ret_t rc = rcl_take_serialized_message(L->subs[s], &c->msg, &info, NULL);
        if (rc == RCL_RET_SUBSCRIPTION_TAKE_FAILED) break;
        if (rc != RCL_RET_OK) {
            atomic_fetch_add(&L->take_errors, 1);
            rcl_reset_error();
            break;
        }
        atomic_fetch_add(&L->taken, 1);
        handle(L, s, &c->msg, &info);
    }
    atomic_store(&c->busy_since, 0);
    pthread_mutex_unlock(&c->mu);
}

/* The start of the oldest take still running (0: none). */
static uint64_t oldest_busy(LoopObject *L) {
    uint64_t oldest = 0;
    for (int s = 0; s < L->nsubs; s++) {
        uint64_t b = atomic_load(&L->sc[s].busy_since);
        if (b && (!oldest || b < oldest)) oldest = b;
    }
    return oldest;
}

/* The rmw's new-message callback (events mode), on the middleware's thread. */
static void on_new_message(const void *user_data, size_t n_events) {
    (void)n_events; /* take until the queue is empty: one call may stand for several messages */
    const sub_ctx_t *c = user_data;
    drain(c->L, c->s, -1);
}

static uint64_t now_real(void) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* Write the heartbeat when it is due, Python's timer checked in within the watchdog and no
 * take has been running (since `busy`, 0: none) for longer than stall_ns; `now` is the pass's. */
static void maybe_beat(LoopObject *L, uint64_t *last_beat, uint64_t now, uint64_t busy) {
    int64_t period = atomic_load(&L->beat_ns);
    if (period <= 0) return;
    if (*last_beat && now - *last_beat < (uint64_t)period) return;
    *last_beat = now;
    if (now - atomic_load(&L->checkin_ns) > (uint64_t)atomic_load(&L->watchdog_ns) ||
        (busy && now - busy > (uint64_t)L->stall_ns)) {
        atomic_fetch_add(&L->withheld, 1);
        return;
    }
    store_t *st = L->api->lock(L->writer);
    if (!st) return;
    L->api->heartbeat(st, (int64_t)now_real(), CLOCK_KIND_SYSTEM);
    L->api->unlock(L->writer);
    atomic_fetch_add(&L->beats, 1);
}

/* Install (or, with cb NULL, remove) the new-message callbacks; 1 when all were installed. */
static int set_callbacks(LoopObject *L, int on) {
    for (int s = 0; s < L->nsubs; s++) {
        rcl_ret_t rc = rcl_subscription_set_on_new_message_callback(L->subs[s], on ? on_new_message : NULL,
                                                                    on ? &L->sc[s] : NULL);
        if (rc != RCL_RET_OK) {
            rcl_reset_error();
            if (on) {
                for (int k = 0; k < s; k++)
                    if (rcl_subscription_set_on_new_message_callback(L->subs[k], NULL, NULL) != RCL_RET_OK)
                        rcl_reset_error();
            }
            return 0;
        }
    }
    return 1;
}

static void *loop_main(void *arg) {
    LoopObject *L = arg;
    rcl_allocator_t alloc = rcl_get_default_allocator();
    rcl_wait_set_t ws = rcl_get_zero_initialized_wait_set();
    uint64_t last_beat = 0;
    int events = 0; /* takes happen in the rmw's new-message callbacks (mode 1) */
    for (int s = 0; s < L->nsubs; s++) {
        if (rmw_serialized_message_init(&L->sc[s].msg, 16384, &alloc) != RMW_RET_OK) {
            set_error(L, "cannot allocate the message buffer");
            goto out;
        }
    }
    refresh_publishers(L);
    events = atomic_load(&L->mode) != 2 && set_callbacks(L, 1);
    atomic_store(&L->mode, events ? 1 : 2);
    if (rcl_wait_set_init(&ws, events ? 0 : (size_t)L->nsubs, 1, 0, 0, 0, 0, L->context, alloc) != RCL_RET_OK) {
        set_error(L, "rcl_wait_set_init failed");
        goto out;
    }
    while (!atomic_load(&L->stop)) {
        uint64_t now = now_mono(), busy = events ? oldest_busy(L) : 0;
        atomic_store(&L->last_pass_ns, busy && busy < now ? busy : now);
        atomic_fetch_add(&L->passes, 1);
        maybe_beat(L, &last_beat, now, busy); /* in the wait mode this thread is the taker */
        if (atomic_load(&L->held_any)) {
            pthread_mutex_lock(&L->held_mu);
            release_held(L, 0);
            pthread_mutex_unlock(&L->held_mu);
        }
        if (rcl_wait_set_clear(&ws) != RCL_RET_OK) {
            set_error(L, "rcl_wait_set_clear failed");
            break;
        }
        if (!events)
            for (int s = 0; s < L->nsubs; s++)
                if (rcl_wait_set_add_subscription(&ws, L->subs[s], NULL) != RCL_RET_OK) {
                    set_error(L, "rcl_wait_set_add_subscription failed");
                    goto out;
                }
        if (rcl_wait_set_add_guard_condition(&ws, L->guard, NULL) != RCL_RET_OK) {
            set_error(L, "rcl_wait_set_add_guard_condition failed");
            break;
        }
        int64_t timeout = L->wait_ns, beat = atomic_load(&L->beat_ns);
        if (beat > 0 && beat < timeout) timeout = beat;
        if (atomic_load(&L->held_any) && HELD_PASS_NS < timeout) timeout = HELD_PASS_NS;
        rcl_ret_t rc = rcl_wait(&ws, timeout);
        if (rc == RCL_RET_TIMEOUT) {
            rcl_reset_error();
            continue;
        }
        if (rc != RCL_RET_OK) {
            set_error(L, "rcl_wait failed");
            break;
        }
        /* Take what is queued on every subscription, at most take_limit from each per pass, so
         * that /tf_static is not starved by a /tf flood and last_pass_ns stays fresh. */
        if (!events)
            for (int s = 0; s < L->nsubs && !atomic_load(&L->stop); s++) drain(L, s, L->take_limit);
    }
out:
    /* Removing a callback waits for one that is running (the rmw calls it under its own lock). */
    if (events) set_callbacks(L, 0);
    pthread_mutex_lock(&L->held_mu); /* nothing taken is lost: store what is still held */
    release_held(L, 1);
    pthread_mutex_unlock(&L->held_mu);
    if (rcl_wait_set_is_valid(&ws) && rcl_wait_set_fini(&ws) != RCL_RET_OK) rcl_reset_error();
    for (int s = 0; s < L->nsubs; s++) {
        pthread_mutex_lock(&L->sc[s].mu);
        if (L->sc[s].msg.buffer && rmw_serialized_message_fini(&L->sc[s].msg) != RMW_RET_OK) rcutils_reset_error();
        pthread_mutex_unlock(&L->sc[s].mu);
    }
    atomic_store(&L->running, 0);
    return NULL;
}

/* ---------------------------------------------------------------- the Python type */

static void *as_pointer(PyObject *o, const char *what) {
    void *p = PyLong_AsVoidPtr(o);
    if (!p && !PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "%s is a null pointer", what);
    return p;
}

/* Loop(writer, keep, context_ptr, node_ptr, guard_ptr, subs, wait_ns, take_limit, events=True,
 *      stall_ns=500 ms)
 * subs: sequence of (subscription_ptr, topic, is_static); events=False: always the wait mode;
 * stall_ns: a take running longer than this withholds the thread's heartbeat. */
static int loop_init(LoopObject *L, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"writer",     "keep",   "context",  "node", "guard", "subs", "wait_ns",
                             "take_limit", "events", "stall_ns", NULL};
    PyObject *writer, *keep, *ctx, *node, *guard, *subs;
    long long wait_ns, stall_ns = 500000000LL;
    int take_limit, events = 1;
    if (L->started) {
        PyErr_SetString(PyExc_RuntimeError, "the loop is already started");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kw, "OOOOOOLi|pL", kwlist, &writer, &keep, &ctx, &node, &guard, &subs,
                                     &wait_ns, &take_limit, &events, &stall_ns))
        return -1;
    PyObject *core = PyImport_ImportModule("shmtf._core");
    if (!core) return -1;
    PyObject *wtype = PyObject_GetAttrString(core, "Writer");
    Py_DECREF(core);
    if (!wtype) return -1;
    int ok = PyObject_IsInstance(writer, wtype);
    Py_DECREF(wtype);
    if (ok <= 0) {
        if (ok == 0) PyErr_SetString(PyExc_TypeError, "writer must be a shmtf._core.Writer");
        return -1;
    }
    L->api = PyCapsule_Import(SHMTF_WRITER_API_CAPSULE, 0);
    if (!L->api) return -1;
    if (L->api->version != SHMTF_WRITER_API_VERSION) {
        PyErr_SetString(PyExc_ImportError, "shmtf._rclloop and shmtf._core are from different builds");
        return -1;
    }
    if (wait_ns <= 0 || take_limit <= 0 || stall_ns <= 0) {
        PyErr_SetString(PyExc_ValueError, "wait_ns, take_limit and stall_ns must be positive");
        return -1;
    }
    if (!(L->context = as_pointer(ctx, "context")) || !(L->node = as_pointer(node, "node")) ||
        !(L->guard = as_pointer(guard, "guard")))
        return -1;
    PyObject *seq = PySequence_Fast(subs, "subs must be a sequence of (pointer, topic, static)");
    if (!seq) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n < 1 || n > MAX_SUBS) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "between 1 and %d subscriptions", MAX_SUBS);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *ptr, *topic;
        int st;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(seq, i), "OUp", &ptr, &topic, &st) ||
            !(L->subs[i] = as_pointer(ptr, "subscription"))) {
            Py_DECREF(seq);
            return -1;
        }
        const char *t = PyUnicode_AsUTF8(topic);
        if (!t || strlen(t) >= sizeof L->topic[i]) {
            Py_DECREF(seq);
            if (t) PyErr_SetString(PyExc_ValueError, "topic name too long");
            return -1;
        }
        strcpy(L->topic[i], t);
        L->is_static[i] = st;
        L->sc[i].L = L;
        L->sc[i].s = (int)i;
    }
    Py_DECREF(seq);
    L->nsubs = (int)n;
    L->wait_ns = wait_ns;
    L->take_limit = take_limit;
    L->stall_ns = stall_ns;
    atomic_store(&L->mode, events ? 0 : 2);
    Py_INCREF(writer);
    Py_XSETREF(L->writer, writer);
    Py_INCREF(keep);
    Py_XSETREF(L->keep, keep);
    atomic_store(&L->last_pass_ns, now_mono());
    return 0;
}

static PyObject *loop_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    (void)args;
    (void)kw;
    LoopObject *L = (LoopObject *)type->tp_alloc(type, 0);
    if (L) {
        pthread_mutex_init(&L->mu, NULL);
        pthread_mutex_init(&L->auth_mu, NULL);
        pthread_mutex_init(&L->held_mu, NULL);
        for (int i = 0; i < MAX_SUBS; i++) pthread_mutex_init(&L->sc[i].mu, NULL);
    }
    return (PyObject *)L;
}

static int do_join(LoopObject *L, double timeout_s) {
    if (!L->started || L->joined) return 1;
    int rc;
    Py_BEGIN_ALLOW_THREADS;
    if (timeout_s < 0) {
        rc = pthread_join(L->thread, NULL);
    } else {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        long long ns = (long long)ts.tv_nsec + (long long)(timeout_s * 1e9);
        ts.tv_sec += (time_t)(ns / 1000000000LL);
        ts.tv_nsec = (long)(ns % 1000000000LL);
        rc = pthread_timedjoin_np(L->thread, NULL, &ts);
    }
    Py_END_ALLOW_THREADS;
    if (rc == 0) L->joined = 1;
    return rc == 0;
}

static void loop_dealloc(LoopObject *L) {
    if (L->started && !L->joined) { /* never let the thread outlive what it uses */
        atomic_store(&L->stop, 1);
        if (rcl_trigger_guard_condition(L->guard) != RCL_RET_OK) rcl_reset_error();
        do_join(L, -1.0);
    }
    Py_XDECREF(L->writer);
    Py_XDECREF(L->keep);
    pthread_mutex_destroy(&L->mu);
    pthread_mutex_destroy(&L->auth_mu);
    pthread_mutex_destroy(&L->held_mu);
    for (int i = 0; i < MAX_SUBS; i++) pthread_mutex_destroy(&L->sc[i].mu);
    Py_TYPE(L)->tp_free((PyObject *)L);
}

static PyObject *loop_start(LoopObject *L, PyObject *unused) {
    (void)unused;
    if (!L->writer) {
        PyErr_SetString(PyExc_RuntimeError, "the loop is not initialised");
        return NULL;
    }
    if (L->started) {
        PyErr_SetString(PyExc_RuntimeError, "the loop is already started");
        return NULL;
    }
    atomic_store(&L->running, 1);
    atomic_store(&L->last_pass_ns, now_mono());
    int rc = pthread_create(&L->thread, NULL, loop_main, L);
    if (rc != 0) {
        atomic_store(&L->running, 0);
        errno = rc;
        return PyErr_SetFromErrno(PyExc_OSError);
    }
    L->started = 1;
    Py_RETURN_NONE;
}

/* stop(timeout_s) -> joined: ask the thread to stop, wake it through the guard, join it. */
static PyObject *loop_stop(LoopObject *L, PyObject *args) {
    double timeout_s = 2.0;
    if (!PyArg_ParseTuple(args, "|d", &timeout_s)) return NULL;
    atomic_store(&L->stop, 1);
    if (L->started && !L->joined && rcl_trigger_guard_condition(L->guard) != RCL_RET_OK) rcl_reset_error();
    return PyBool_FromLong(do_join(L, timeout_s));
}

static PyObject *loop_stats(LoopObject *L, PyObject *unused) {
    (void)unused;
    PyObject *err = atomic_load(&L->has_error) ? PyUnicode_FromString(L->error) : Py_NewRef(Py_None);
    if (!err) return NULL;
    int mode = atomic_load(&L->mode);
    return Py_BuildValue("{s:K,s:K,s:K,s:K,s:K,s:K,s:K,s:K,s:O,s:N,s:s,s:K,s:K,s:K}", "taken",
                         (unsigned long long)L->taken, "stored", (unsigned long long)L->stored, "malformed",
                         (unsigned long long)L->malformed, "take_errors", (unsigned long long)L->take_errors,
                         "unknown_publisher", (unsigned long long)L->unknown, "graph_refreshes",
                         (unsigned long long)L->refreshes, "passes", (unsigned long long)L->passes,
                         "last_pass_ns", (unsigned long long)atomic_load(&L->last_pass_ns), "running",
                         atomic_load(&L->running) ? Py_True : Py_False, "error", err, "mode",
                         mode == 1 ? "events" : mode == 2 ? "wait" : "starting", "beats",
                         (unsigned long long)atomic_load(&L->beats), "beats_withheld",
                         (unsigned long long)atomic_load(&L->withheld), "statics_held_for_name",
                         (unsigned long long)atomic_load(&L->held_total));
}

/* set_beat(period_ns, watchdog_ns): the thread writes the heartbeat every period_ns (system
 * time) while checkin() was called within watchdog_ns; period_ns 0: it writes none. */
static PyObject *loop_set_beat(LoopObject *L, PyObject *args) {
    long long period, watchdog;
    if (!PyArg_ParseTuple(args, "LL", &period, &watchdog)) return NULL;
    if (period < 0 || watchdog <= 0) {
        PyErr_SetString(PyExc_ValueError, "period_ns must be >= 0 and watchdog_ns positive");
        return NULL;
    }
    atomic_store(&L->checkin_ns, now_mono());
    atomic_store(&L->watchdog_ns, watchdog);
    atomic_store(&L->beat_ns, period);
    if (L->started && !L->joined && rcl_trigger_guard_condition(L->guard) != RCL_RET_OK) rcl_reset_error();
    Py_RETURN_NONE;
}

/* checkin(): Python's timer is alive (the watchdog of the thread's heartbeat). */
static PyObject *loop_checkin(LoopObject *L, PyObject *unused) {
    (void)unused;
    atomic_store(&L->checkin_ns, now_mono());
    Py_RETURN_NONE;
}

/* take_rejections() -> (list of (reason, child, parent, all, why), records not kept, by reason) */
static PyObject *loop_take_rejections(LoopObject *L, PyObject *unused) {
    (void)unused;
    reject_rec_t copy[REJECT_RING];
    int n;
    uint64_t dropped[SHMTF_N_REASONS];
    pthread_mutex_lock(&L->mu);
    n = L->rj_count;
    for (int i = 0; i < n; i++) copy[i] = L->rejects[(L->rj_head + i) % REJECT_RING];
    L->rj_count = 0;
    L->rj_head = 0;
    memcpy(dropped, L->rj_dropped, sizeof dropped);
    memset(L->rj_dropped, 0, sizeof L->rj_dropped);
    pthread_mutex_unlock(&L->mu);
    PyObject *list = PyList_New(0);
    if (!list) return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *t = Py_BuildValue("(iy#y#Is)", copy[i].reason, copy[i].child, (Py_ssize_t)strlen(copy[i].child),
                                    copy[i].parent, (Py_ssize_t)strlen(copy[i].parent), copy[i].all, copy[i].why);
        if (!t || PyList_Append(list, t) < 0) {
            Py_XDECREF(t);
            Py_DECREF(list);
            return NULL;
        }
        Py_DECREF(t);
    }
    PyObject *by_reason = PyTuple_New(SHMTF_N_REASONS);
    for (int i = 0; by_reason && i < SHMTF_N_REASONS; i++)
        PyTuple_SET_ITEM(by_reason, i, PyLong_FromUnsignedLongLong(dropped[i]));
    if (!by_reason) {
        Py_DECREF(list);
        return NULL;
    }
    return Py_BuildValue("(NN)", list, by_reason);
}

/* publishers() -> {gid bytes: node name}: the loop's current table (tests, diagnostics). */
static PyObject *loop_publishers(LoopObject *L, PyObject *unused) {
    (void)unused;
    PyObject *d = PyDict_New();
    if (!d) return NULL;
    pthread_mutex_lock(&L->mu);
    publisher_t copy[MAX_PUBLISHERS];
    int n = L->npubs;
    memcpy(copy, L->pubs, (size_t)n * sizeof copy[0]);
    pthread_mutex_unlock(&L->mu);
    for (int i = 0; i < n; i++) {
        PyObject *k = PyBytes_FromStringAndSize((const char *)copy[i].gid, RMW_GID_STORAGE_SIZE);
        PyObject *v = PyUnicode_DecodeUTF8(copy[i].name, (Py_ssize_t)copy[i].len, "replace");
        if (!k || !v || PyDict_SetItem(d, k, v) < 0) {
            Py_XDECREF(k);
            Py_XDECREF(v);
            Py_DECREF(d);
            return NULL;
        }
        Py_DECREF(k);
        Py_DECREF(v);
    }
    return d;
}

static PyMethodDef loop_methods[] = {
    {"start", (PyCFunction)loop_start, METH_NOARGS, "start(): start the thread"},
    {"stop", (PyCFunction)loop_stop, METH_VARARGS, "stop(timeout_s=2.0) -> joined"},
    {"stats", (PyCFunction)loop_stats, METH_NOARGS,
     "stats() -> dict of counters, last_pass_ns, running, error, mode, beats, beats_withheld"},
    {"set_beat", (PyCFunction)loop_set_beat, METH_VARARGS,
     "set_beat(period_ns, watchdog_ns): the thread writes the heartbeat (0: it does not)"},
    {"checkin", (PyCFunction)loop_checkin, METH_NOARGS, "checkin(): Python's timer is alive"},
    {"take_rejections", (PyCFunction)loop_take_rejections, METH_NOARGS,
     "take_rejections() -> ([(reason, child, parent, all_reasons, why)], (not kept, by reason))"},
    {"publishers", (PyCFunction)loop_publishers, METH_NOARGS, "publishers() -> {gid: node}"},
    {NULL}};

static PyTypeObject LoopType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf._rclloop.Loop",
    .tp_basicsize = sizeof(LoopObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Loop(writer, keep, context, node, guard, subs, wait_ns, take_limit, events=True, stall_ns=5e8): the C take loop.",
    .tp_new = loop_new,
    .tp_init = (initproc)loop_init,
    .tp_dealloc = (destructor)loop_dealloc,
    .tp_methods = loop_methods,
};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "shmtf._rclloop",
                                       "shmtf's /tf take loop over rcl, in C.", -1, NULL};

PyMODINIT_FUNC PyInit__rclloop(void) {
    if (PyType_Ready(&LoopType) < 0) return NULL;
    PyObject *m = PyModule_Create(&moduledef);
    if (!m) return NULL;
    PyModule_AddObjectRef(m, "Loop", (PyObject *)&LoopType);
    PyModule_AddIntConstant(m, "GID_SIZE", RMW_GID_STORAGE_SIZE);
    return m;
}
