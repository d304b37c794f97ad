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
#include "rclloop.h"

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
