/*
 * shmtf._rclloop's rejections: the refused transforms and malformed messages of the takers go
 * into a small ring (REJECT_RING records) that Python drains to log them, rate-limited there.
 * A full ring keeps one record of every reason it holds and counts the rest by reason, so a
 * flood of one refusal does not hide a rarer one from the log.
 */
#include "rclloop.h"

static void keep_name(char *out, const char *s, size_t n) {
    size_t k = n < REJECT_NAME_KEEP - 1 ? n : REJECT_NAME_KEEP - 1;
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

void on_reject(void *ctx, int reason, uint32_t all, const tf_in_t *t) {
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

void on_malformed(LoopObject *L, size_t len, const char *why) {
    reject_rec_t *r = reject_slot(L, R_MALFORMED_MESSAGE);
    if (!r) return;
    r->reason = R_MALFORMED_MESSAGE;
    snprintf(r->why, sizeof r->why, "malformed TFMessage (%zu bytes): %s", len, why ? why : "?");
    pthread_mutex_unlock(&L->mu);
}

/* take_rejections() -> (list of (reason, child, parent, all, why), records not kept, by reason) */
PyObject *loop_take_rejections(LoopObject *L, PyObject *unused) {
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

