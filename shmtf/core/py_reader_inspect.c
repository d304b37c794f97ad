/*
 * shmtf._core.Reader's inspection: tf2's frame texts, the frames and samples the segment holds,
 * its header, state and writer clock, and the notify word readers sleep on.
 */
#include "py_core.h"

#include "wait.h"
#include "query.h"

/* tf2 allFramesAsString / allFramesAsYAML (text.h) as a new str. */
static PyObject *frames_text(ReaderObject *r, int yaml) {
    if (reader_refresh(r) < 0) return NULL;
    strbuf_t b;
    sb_init(&b);
    int rc = yaml ? text_all_frames_as_yaml(&b, &r->seg, &r->cnames)
                  : text_all_frames_as_string(&b, &r->seg, &r->cnames);
    if (rc != SHMTF_OK) {
        raise_text(rc, &b);
        return NULL;
    }
    PyObject *res = sb_unicode(&b);
    sb_free(&b);
    return res;
}

static PyObject *all_frames_as_string(ReaderObject *r) { return r->ov ? overlay_all_frames(r) : frames_text(r, 0); }

PyObject *reader_all_frames_as_yaml(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_check_state(r) < 0) return NULL;
    return frames_text(r, 1);
}

PyObject *reader_all_frames_as_string(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_check_state(r) < 0) return NULL;
    return all_frames_as_string(r);
}

static PyObject *info_tuple(ReaderObject *r, uint32_t id, const frame_info_t *fi) {
    const sample_t *nw = &fi->newest;
    PyObject *auth = PyUnicode_DecodeUTF8(fi->authority, (Py_ssize_t)fi->auth_len, "strict");
    if (!auth) {
        PyErr_Clear();
        PyErr_Format(E_Corrupt, "corrupt segment: frame %u has an authority that is not UTF-8", id);
        return NULL;
    }
    PyObject *parent = fi->count ? PyUnicode_FromString(own_name(r, nw->parent)) : Py_NewRef(Py_None);
    if (!parent) {
        Py_DECREF(auth);
        return NULL;
    }
    PyObject *other = PyUnicode_DecodeUTF8(fi->other_authority, (Py_ssize_t)fi->other_auth_len, "strict");
    if (!other) {
        PyErr_Clear();
        Py_DECREF(auth);
        Py_DECREF(parent);
        PyErr_Format(E_Corrupt, "corrupt segment: frame %u has an other authority that is not UTF-8", id);
        return NULL;
    }
    static const char *kinds[] = {"none", "dynamic", "static"};
    return Py_BuildValue("{sOsNsssIsLsLsNsKsKsNsK}", "name", PyList_GET_ITEM(r->ids, id - 1), "parent", parent,
                         "kind", kinds[fi->kind], "count", fi->count, "newest_ns", (long long)nw->stamp,
                         "oldest_ns", (long long)fi->oldest.stamp, "authority", auth, "inserts",
                         (unsigned long long)fi->inserts, "last_insert_mono_ns", (unsigned long long)fi->last_insert_ns,
                         "other_authority", other, "authority_changes", (unsigned long long)fi->auth_changes);
}

PyObject *reader_frames(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_live(r) < 0 || reader_refresh(r) < 0) return NULL;
    uint32_t fc = (uint32_t)PyList_GET_SIZE(r->ids);
    PyObject *list = PyList_New(0);
    for (uint32_t id = 1; list && id <= fc; id++) {
        /* each row is a dict, whose allocation may run the garbage collector and so finalizers
         * (Python code that could release or re-initialise this reader) */
        if (reader_live(r) < 0 || id > (uint32_t)PyList_GET_SIZE(r->ids)) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_RuntimeError, "reader re-initialised during frames()");
            Py_DECREF(list);
            return NULL;
        }
        frame_info_t fi;
        strbuf_t err;
        sb_init(&err);
        int rc = q_frame_info(&r->seg, &r->cnames, id, &fi, &err); /* the core's checks (query.c) */
        if (rc != SHMTF_OK) {
            raise_text(rc, &err);
            Py_DECREF(list);
            return NULL;
        }
        PyObject *t = info_tuple(r, id, &fi);
        if (!t || PyList_Append(list, t) < 0) {
            Py_XDECREF(t);
            Py_DECREF(list);
            return NULL;
        }
        Py_DECREF(t);
    }
    return list;
}

PyObject *reader_samples(ReaderObject *r, PyObject *name) {
    if (reader_live(r) < 0) return NULL;
    long id = reader_find(r, name);
    if (id <= 0) {
        if (id == 0) PyErr_Format(PyExc_KeyError, "no frame %R", name);
        return NULL;
    }
    sample_t *buf = PyMem_Malloc(sizeof(sample_t) * r->seg.ring_capacity);
    if (!buf) return PyErr_NoMemory();
    int n = frame_read_samples(&r->seg, (uint32_t)id, buf, r->seg.ring_capacity);
    if (n < 0) {
        PyMem_Free(buf);
        walk_err_t e = {.code = -n == GD_CORRUPT ? WALK_CORRUPT : WALK_CONTENDED, .frame = (uint32_t)id};
        raise_walk(r, &e, 0, 0);
        return NULL;
    }
    PyObject *list = PyList_New(n);
    for (int i = 0; list && i < n; i++) {
        sample_t *s = &buf[i];
        PyObject *t = Py_BuildValue("(Ls(ddd)(dddd))", (long long)s->stamp, own_name(r, s->parent), s->t[0],
                                    s->t[1], s->t[2], s->q[0], s->q[1], s->q[2], s->q[3]);
        if (!t) {
            Py_CLEAR(list);
            break;
        }
        PyList_SET_ITEM(list, i, t);
    }
    PyMem_Free(buf);
    return list;
}

PyObject *reader_header(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (!r->has_view) {
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return NULL;
    }
    return header_dict(r->seg.base);
}

PyObject *reader_names(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (reader_live(r) < 0 || reader_refresh(r) < 0) return NULL;
    return PyList_GetSlice(r->ids, 0, PyList_GET_SIZE(r->ids));
}

PyObject *reader_state(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (!r->has_view) Py_RETURN_NONE;
    return PyLong_FromUnsignedLong(ld32_acq(r->seg.base + H_STATE));
}

PyObject *reader_clock(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (!r->has_view) {
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return NULL;
    }
    const uint8_t *b = r->seg.base;
    return Py_BuildValue("(KLI)", (unsigned long long)ld64(b + H_HEARTBEAT_NS), (long long)ld64(b + H_WRITER_TIME_NS),
                         ld32(b + H_CLOCK_KIND));
}

/* notify_word() -> the header's notify word (H_NOTIFY), which the writer bumps after a change. */
PyObject *reader_notify_word(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (!r->has_view) {
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return NULL;
    }
    return PyLong_FromUnsignedLong(ld32_acq(r->seg.base + H_NOTIFY));
}

/* wait_notify(last, timeout_ns) -> word: sleep (GIL released) until the notify word differs
 * from `last` or timeout_ns passes (< 0: no timeout); return the word then. A FUTEX_WAIT through
 * the reader's read-only mapping: the kernel only reads the word. */
PyObject *reader_wait_notify(ReaderObject *r, PyObject *args) {
    unsigned int last;
    long long timeout_ns;
    if (!PyArg_ParseTuple(args, "IL", &last, &timeout_ns)) return NULL;
    if (!r->has_view) {
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return NULL;
    }
    Py_buffer hold; /* keeps the mapping alive while the GIL is released */
    if (PyObject_GetBuffer(r->view.obj, &hold, PyBUF_SIMPLE) < 0) return NULL;
    const uint8_t *base = r->seg.base;
    Py_BEGIN_ALLOW_THREADS;
    notify_wait(base, (uint32_t)last, timeout_ns);
    Py_END_ALLOW_THREADS;
    unsigned long now = ld32_acq(base + H_NOTIFY);
    PyBuffer_Release(&hold);
    return PyLong_FromUnsignedLong(now);
}

PyObject *reader_incarnation(ReaderObject *r, void *c) {
    (void)c;
    return PyLong_FromUnsignedLongLong(r->seg.incarnation);
}
