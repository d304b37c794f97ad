/*
 * shmtf._rclloop's rejections: the refused transforms and malformed messages of the takers go
 * into a small ring (REJECT_RING records, the oldest dropped and counted when it is full) that
 * Python drains to log them, rate-limited there.
 */
#include "rclloop.h"

static void keep_name(char *out, const char *s, size_t n) {
    size_t k = n < REJECT_NAME_KEEP - 1 ? n : REJECT_NAME_KEEP - 1;
    memcpy(out, s, k);
    out[k] = '\0';
}

static reject_rec_t *reject_slot(LoopObject *L) {
    pthread_mutex_lock(&L->mu);
    if (L->rj_count == REJECT_RING) { /* drop the oldest; Python is told how many */
        L->rj_head = (L->rj_head + 1) % REJECT_RING;
        L->rj_count--;
        L->rj_dropped++;
    }
    reject_rec_t *r = &L->rejects[(L->rj_head + L->rj_count) % REJECT_RING];
    L->rj_count++;
    memset(r, 0, sizeof *r);
    return r; /* caller fills it and unlocks */
}

void on_reject(void *ctx, int reason, uint32_t all, const tf_in_t *t) {
    LoopObject *L = ctx;
    reject_rec_t *r = reject_slot(L);
    r->reason = reason;
    r->all = all;
    keep_name(r->child, t->child, t->child_len);
    keep_name(r->parent, t->parent, t->parent_len);
    r->child_len = t->child_len;
    r->parent_len = t->parent_len;
    pthread_mutex_unlock(&L->mu);
}

void on_malformed(LoopObject *L, size_t len, const char *why) {
    reject_rec_t *r = reject_slot(L);
    r->reason = R_MALFORMED_MESSAGE;
    snprintf(r->why, sizeof r->why, "malformed TFMessage (%zu bytes): %s", len, why ? why : "?");
    pthread_mutex_unlock(&L->mu);
}

/* take_rejections() -> (list of (reason, child, parent, all, why), dropped) */
PyObject *loop_take_rejections(LoopObject *L, PyObject *unused) {
    (void)unused;
    reject_rec_t copy[REJECT_RING];
    int n;
    uint64_t dropped;
    pthread_mutex_lock(&L->mu);
    n = L->rj_count;
    for (int i = 0; i < n; i++) copy[i] = L->rejects[(L->rj_head + i) % REJECT_RING];
    L->rj_count = 0;
    L->rj_head = 0;
    dropped = L->rj_dropped;
    L->rj_dropped = 0;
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
    return Py_BuildValue("(NK)", list, (unsigned long long)dropped);
}

