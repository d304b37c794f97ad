/*
 * The floor under the writer: a C subscriber of /tf over rcl that takes every message
 * serialized and does nothing else (no parse, no store).
 *
 * bench/ingest.py builds it (``--paths rclfloor``) against the venv's rcl and the project's
 * tf2_msgs, and runs it where the writer would run: same QoS as the writer's /tf subscription
 * (reliable, volatile, keep last 100), and the writer's way of taking (in the rmw's
 * new-message callback, on the middleware's receive thread). What it costs is what DDS and rcl
 * cost before shmtf does anything, so the writer's CPU over this is shmtf's own share.
 *
 * Prints {"event": "tick", "at_s": s, "messages": n} every 0.5 s (as the bench's other roles),
 * and stops on SIGINT or SIGTERM.
 *
 * With `--latency CHILD SECONDS` (bench/latency.py) it is instead the floor of publish-to-
 * receipt: for each message whose first transform's child_frame_id is CHILD it records
 * CLOCK_REALTIME on entering the callback minus the message's stamp (the publisher's system
 * time), says {"event": "ready"} once the stream flows, and after SECONDS prints
 * {"event": "result", "latency_us": [...]} and exits.
 */
#define _GNU_SOURCE
#include <signal.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <rcl/error_handling.h>
#include <rcl/rcl.h>
#include <rcl/subscription.h>
#include <rmw/serialized_message.h>
#include <rosidl_runtime_c/message_type_support_struct.h>
#include <tf2_msgs/msg/tf_message.h>

static volatile sig_atomic_t stop;
static atomic_ullong messages;
static rcl_subscription_t sub;
static rcl_serialized_message_t buf;

#define MAX_LAT 1000000
static const char *lat_child; /* --latency: the frame to time, else NULL */
static size_t lat_child_len;
static double *lat_us;
static atomic_size_t n_lat;

static uint64_t real_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static uint32_t le32(const uint8_t *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }

/* The latency of one serialized TFMessage (little-endian CDR), when its first child is lat_child. */
static void time_message(uint64_t now) {
    const uint8_t *d = buf.buffer;
    size_t len = buf.buffer_length;
    if (len < 24) return;
    uint32_t flen = le32(d + 4 + 12); /* after the CDR header, the count and the stamp */
    size_t at = 4 + 16 + (size_t)flen;
    at += (4 - (at - 4) % 4) % 4;
    if (at + 4 > len) return;
    uint32_t clen = le32(d + at);
    if (clen == 0 || at + 4 + clen > len || clen - 1 != lat_child_len || memcmp(d + at + 4, lat_child, lat_child_len))
        return;
    int64_t stamp = (int64_t)(int32_t)le32(d + 8) * 1000000000LL + (int64_t)le32(d + 12);
    size_t i = atomic_fetch_add(&n_lat, 1);
    if (i < MAX_LAT) lat_us[i] = (double)((int64_t)now - stamp) / 1e3;
}

static void on_signal(int sig) {
    (void)sig;
    stop = 1;
}

static void on_new_message(const void *user_data, size_t n) {
    (void)user_data;
    (void)n;
    uint64_t now = real_ns();
    for (;;) {
        rmw_message_info_t info = rmw_get_zero_initialized_message_info();
        if (rcl_take_serialized_message(&sub, &buf, &info, NULL) != RCL_RET_OK) {
            rcl_reset_error();
            return;
        }
        atomic_fetch_add(&messages, 1);
        if (lat_child) time_message(now);
        now = real_ns();
    }
}

static double mono_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec / 1e9;
}

#define CHECK(call)                                                          \
    do {                                                                     \
        if ((call) != RCL_RET_OK) {                                          \
            fprintf(stderr, "%s: %s\n", #call, rcl_get_error_string().str); \
            return 1;                                                        \
        }                                                                    \
    } while (0)

int main(int argc, char **argv) {
    double seconds = 0.0;
    if (argc >= 4 && strcmp(argv[1], "--latency") == 0) {
        lat_child = argv[2];
        lat_child_len = strlen(lat_child);
        seconds = atof(argv[3]);
        lat_us = calloc(MAX_LAT, sizeof *lat_us);
        if (!lat_us) return 1;
        argc = 1; /* the rest is ours, not rcl's */
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    rcl_allocator_t alloc = rcl_get_default_allocator();
    rcl_init_options_t opts = rcl_get_zero_initialized_init_options();
    CHECK(rcl_init_options_init(&opts, alloc));
    rcl_context_t ctx = rcl_get_zero_initialized_context();
    CHECK(rcl_init(argc, (const char **)argv, &opts, &ctx));
    rcl_node_t node = rcl_get_zero_initialized_node();
    rcl_node_options_t nopts = rcl_node_get_default_options();
    CHECK(rcl_node_init(&node, "ingest_rcl_floor", "", &ctx, &nopts));
    sub = rcl_get_zero_initialized_subscription();
    rcl_subscription_options_t sopts = rcl_subscription_get_default_options();
    sopts.qos.history = RMW_QOS_POLICY_HISTORY_KEEP_LAST;
    sopts.qos.depth = 100;
    sopts.qos.reliability = RMW_QOS_POLICY_RELIABILITY_RELIABLE;
    sopts.qos.durability = RMW_QOS_POLICY_DURABILITY_VOLATILE;
    const rosidl_message_type_support_t *ts = ROSIDL_GET_MSG_TYPE_SUPPORT(tf2_msgs, msg, TFMessage);
    CHECK(rcl_subscription_init(&sub, &node, ts, "/tf", &sopts));
    buf = rmw_get_zero_initialized_serialized_message();
    if (rmw_serialized_message_init(&buf, 16384, &alloc) != RMW_RET_OK) return 1;
    CHECK(rcl_subscription_set_on_new_message_callback(&sub, on_new_message, NULL));
    double t0 = mono_s();
    if (lat_child) { /* the floor of bench/latency.py: wait for the stream, then time it */
        struct timespec tick = {0, 10000000L}, warm = {1, 0};
        while (!stop && atomic_load(&n_lat) == 0) nanosleep(&tick, NULL);
        nanosleep(&warm, NULL); /* what queued up while matching goes by */
        atomic_store(&n_lat, 0);
        printf("{\"event\": \"ready\"}\n");
        fflush(stdout);
        double started = mono_s();
        while (!stop && mono_s() - started < seconds) nanosleep(&tick, NULL);
        CHECK(rcl_subscription_set_on_new_message_callback(&sub, NULL, NULL));
        size_t n_done = atomic_load(&n_lat);
        if (n_done > MAX_LAT) n_done = MAX_LAT;
        printf("{\"event\": \"result\", \"latency_us\": [");
        for (size_t i = 0; i < n_done; i++) printf(i ? ", %.3f" : "%.3f", lat_us[i]);
        printf("]}\n");
        fflush(stdout);
    } else {
        printf("{\"event\": \"ready\", \"at_s\": 0.0}\n");
        fflush(stdout);
        while (!stop) {
            struct timespec half = {0, 500000000L};
            nanosleep(&half, NULL);
            printf("{\"event\": \"tick\", \"at_s\": %.6f, \"messages\": %llu}\n", mono_s() - t0,
                   (unsigned long long)atomic_load(&messages));
            fflush(stdout);
        }
    }
    CHECK(rcl_subscription_set_on_new_message_callback(&sub, NULL, NULL));
    CHECK(rcl_subscription_fini(&sub, &node));
    CHECK(rcl_node_fini(&node));
    CHECK(rcl_shutdown(&ctx));
    CHECK(rcl_context_fini(&ctx));
    return 0;
}
