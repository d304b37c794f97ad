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
 */
#define _GNU_SOURCE
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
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

static void on_signal(int sig) {
    (void)sig;
    stop = 1;
}

static void on_new_message(const void *user_data, size_t n) {
    (void)user_data;
    (void)n;
    for (;;) {
        rmw_message_info_t info = rmw_get_zero_initialized_message_info();
        if (rcl_take_serialized_message(&sub, &buf, &info, NULL) != RCL_RET_OK) {
            rcl_reset_error();
            return;
        }
        atomic_fetch_add(&messages, 1);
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
    printf("{\"event\": \"ready\", \"at_s\": 0.0}\n");
    fflush(stdout);
    while (!stop) {
        struct timespec half = {0, 500000000L};
        nanosleep(&half, NULL);
        printf("{\"event\": \"tick\", \"at_s\": %.6f, \"messages\": %llu}\n", mono_s() - t0,
               (unsigned long long)atomic_load(&messages));
        fflush(stdout);
    }
    CHECK(rcl_subscription_set_on_new_message_callback(&sub, NULL, NULL));
    CHECK(rcl_subscription_fini(&sub, &node));
    CHECK(rcl_node_fini(&node));
    CHECK(rcl_shutdown(&ctx));
    CHECK(rcl_context_fini(&ctx));
    return 0;
}
