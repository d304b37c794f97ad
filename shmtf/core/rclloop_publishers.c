/*
 * shmtf._rclloop's publisher table: which node published a message. Each message's
 * rmw_message_info_t.publisher_gid is matched against the publishers of the subscribed topics
 * in the ROS graph, and the node's fully qualified name becomes the transforms' authority.
 */
#include "rclloop.h"

static void full_name(char *out, size_t *len, const char *ns, const char *name) {
    int n;
    if (!ns || !*ns || strcmp(ns, "/") == 0) n = snprintf(out, SHMTF_AUTHORITY_CAPACITY, "/%s", name ? name : "");
    else n = snprintf(out, SHMTF_AUTHORITY_CAPACITY, "%s/%s", ns, name ? name : "");
    if (n < 0) n = 0;
    *len = (size_t)n < SHMTF_AUTHORITY_CAPACITY ? (size_t)n : SHMTF_AUTHORITY_CAPACITY - 1;
}

/* Replace the table with the graph's current publishers of every subscribed topic. */
void refresh_publishers(LoopObject *L) {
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
void authority_into(LoopObject *L, const uint8_t *gid, publisher_t *out) {
    pthread_mutex_lock(&L->auth_mu);
    const publisher_t *p = authority_of(L, gid);
    if (p) *out = *p;
    else out->len = 0;
    pthread_mutex_unlock(&L->auth_mu);
}

/* publishers() -> {gid bytes: node name}: the loop's current table (tests, diagnostics). */
PyObject *loop_publishers(LoopObject *L, PyObject *unused) {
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
