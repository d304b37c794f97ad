/*
 * shmtf._rclloop's thread: it takes (in the rmw's new-message callbacks, or itself after
 * rcl_wait), stores through _core's writer API, and writes the heartbeat when asked
 * (rclloop.c has the design).
 */
#include "rclloop.h"

static void set_error(LoopObject *L, const char *what) {
    snprintf(L->error, sizeof L->error, "%s: %s", what, rcl_get_error_string().str);
    rcl_reset_error();
    atomic_store(&L->has_error, 1);
}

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

/* A static message from a publisher the graph does not name yet is held for its name (see
 * rclloop.c); everything else is stored at once. */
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

void *loop_main(void *arg) {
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
