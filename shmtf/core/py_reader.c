/*
 * shmtf._core.Reader: the reader's state (the mapping, its validated header, the frame names
 * and the core's name table), putting it in place and letting it go, and the type with its
 * method table. The methods are defined by the file of their kind (py_core.h lists them).
 */
#include "py_core.h"

#include <stdlib.h>

#include "query.h"

/* Bring the core's name table `t` of `seg` up to date (names.c checks every name), and add the
 * new names to `names` (str -> id) and `ids` (id order) as interned strs. */
static int names_sync(shmtf_names_t *t, const seg_t *seg, PyObject *names, PyObject *ids) {
    char why[160];
    int rc = ntab_refresh(t, seg, why, sizeof why);
    /* the names the core took (even if it stopped at a bad one) become interned strs */
    for (uint32_t id = (uint32_t)PyList_GET_SIZE(ids) + 1; id <= t->count; id++) {
        size_t n;
        const char *s = ntab_get(t, id, &n);
        PyObject *name = PyUnicode_DecodeUTF8(s, (Py_ssize_t)n, "strict");
        if (!name) return -1;
        PyUnicode_InternInPlace(&name); /* the dict then matches a caller's literal by identity */
        PyObject *idv = PyLong_FromUnsignedLong(id);
        int err = idv ? PyDict_SetItem(names, name, idv) : -1;
        if (err == 0) err = PyList_Append(ids, name);
        Py_XDECREF(idv);
        Py_DECREF(name);
        if (err < 0) return -1;
    }
    if (rc != SHMTF_OK) {
        PyErr_SetString(rc == SHMTF_E_NO_MEMORY ? PyExc_MemoryError : E_Corrupt, why);
        return -1;
    }
    return 0;
}

int reader_refresh(ReaderObject *r) {
    if (!r->has_view) { /* released by Python code that ran inside a call (a finalizer) */
        PyErr_SetString(PyExc_ValueError, "reader is released");
        return -1;
    }
    return names_sync(&r->cnames, &r->seg, r->names, r->ids);
}

/* frame id of a name, 0 if unknown, -1 on error */
long reader_find(ReaderObject *r, PyObject *name) {
    if (!PyUnicode_CheckExact(name)) {
        /* A str subclass's __hash__ or __eq__ is Python code, which could release this reader
         * and unmap the segment under the caller: the dict is searched with an exact copy. */
        if (!PyUnicode_Check(name)) {
            PyErr_Format(PyExc_TypeError, "frame names must be str, not %.100s", Py_TYPE(name)->tp_name);
            return -1;
        }
        PyObject *copy = PyUnicode_FromObject(name); /* copies a subclass; runs no Python code */
        if (!copy) return -1;
        long id = reader_find(r, copy);
        Py_DECREF(copy);
        return id;
    }
    if (r->ov) return overlay_find(r, name);
    PyObject *v = PyDict_GetItemWithError(r->names, name);
    if (!v) {
        if (PyErr_Occurred()) return -1;
        if (reader_refresh(r) < 0) return -1;
        v = PyDict_GetItemWithError(r->names, name);
        if (!v) return PyErr_Occurred() ? -1 : 0;
    }
    return PyLong_AsLong(v);
}

const char *reader_name(ReaderObject *r, uint32_t id) {
    if (r->ov) return overlay_name(r, id);
    if (id > r->cnames.count && reader_refresh(r) < 0) PyErr_Clear();
    return ntab_get(&r->cnames, id, NULL);
}

/* The tf2 message for a failed walk (text.h), as a new str; exception class in *cls. */
PyObject *walk_message(ReaderObject *r, const walk_err_t *e, uint32_t target, uint32_t source, PyObject **cls) {
    strbuf_t b;
    sb_init(&b);
    int status;
    if (r->ov) {
        text_namer_t nm = {overlay_namer_name, overlay_namer_all, r};
        status = text_walk_error_named(&b, &nm, e, target, source);
    } else {
        status = text_walk_error(&b, &r->seg, &r->cnames, e, target, source);
    }
    *cls = status_class(status);
    PyObject *m = sb_unicode(&b);
    sb_free(&b);
    return m;
}

void raise_walk(ReaderObject *r, const walk_err_t *e, uint32_t target, uint32_t source) {
    PyObject *cls = NULL;
    PyObject *m = walk_message(r, e, target, source, &cls);
    if (m) {
        PyErr_SetObject(cls, m);
        Py_DECREF(m);
    }
}

static void reader_install(ReaderObject *r, Py_buffer *view, const seg_t *seg, PyObject *names, PyObject *ids,
                           shmtf_names_t *cnames);

/*
 * Reader(buffer). Everything is built aside first and put in place only once it is whole, so a
 * failed __init__ leaves the reader as it was (unusable if it never opened, else unchanged), and
 * a second one lets go of the first buffer, names and name cache. Nothing here runs Python code
 * between putting the new state in place and releasing the old.
 */
static int reader_init(ReaderObject *r, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"buffer", NULL};
    PyObject *buf;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O", kwlist, &buf)) return -1;
    Py_buffer view;
    if (PyObject_GetBuffer(buf, &view, PyBUF_SIMPLE) < 0) return -1;
    seg_t seg;
    uint32_t version = 0;
    const char *why = seg_validate(&seg, view.buf, (uint64_t)view.len, &version);
    PyObject *names = NULL, *ids = NULL;
    shmtf_names_t cnames;
    ntab_init(&cnames);
    if (why) {
        if (why == SEG_ERR_VERSION)
            PyErr_Format(E_Version, "segment has format version %u; this shmtf reads version %u", version,
                         SHMTF_FORMAT_VERSION);
        else
            PyErr_Format(E_Corrupt, "not a usable shmtf segment: %s", why);
        goto fail;
    }
    names = PyDict_New();
    ids = PyList_New(0);
    if (!names || !ids || names_sync(&cnames, &seg, names, ids) < 0) goto fail;
    reader_install(r, &view, &seg, names, ids, &cnames);
    return 0;
fail:
    ntab_free(&cnames);
    Py_XDECREF(names);
    Py_XDECREF(ids);
    PyBuffer_Release(&view);
    return -1;
}

/* Put a whole new state in place (taking over the references), then drop the old one. */
static void reader_install(ReaderObject *r, Py_buffer *view, const seg_t *seg, PyObject *names, PyObject *ids,
                           shmtf_names_t *cnames) {
    Py_buffer old_view = r->view;
    shmtf_names_t old_cnames = r->cnames;
    int had_view = r->has_view;
    PyObject *old_names = r->names, *old_ids = r->ids, *old_nc[NAME_CACHE];
    r->view = *view;
    r->has_view = 1;
    r->seg = *seg;
    r->names = names;
    r->ids = ids;
    r->cnames = *cnames; /* the reader owns the table now */
    walk_ctx_init(&r->ctx, &r->seg); /* the cursors described the old segment */
    r->ctx.contended_ns = GIL_CONTENDED_NS; /* the scalar lookups hold the GIL (py_core.h) */
    overlay_free(r);                 /* as did an overlay's translation tables (set_shared again) */
    ov_born_free(&r->born);          /* and the frames' birth order */
    for (int i = 0; i < NAME_CACHE; i++) {  /* and so did the cached ids */
        old_nc[i] = r->nc_name[i];
        r->nc_name[i] = NULL;
        r->nc_id[i] = 0;
    }
    if (had_view) PyBuffer_Release(&old_view);
    ntab_free(&old_cnames);
    Py_XDECREF(old_names);
    Py_XDECREF(old_ids);
    for (int i = 0; i < NAME_CACHE; i++) Py_XDECREF(old_nc[i]);
}

static void reader_dealloc(ReaderObject *r) {
    overlay_free(r);
    ov_born_free(&r->born);
    for (int i = 0; i < NAME_CACHE; i++) Py_XDECREF(r->nc_name[i]);
    q_plan_free(&r->plan);
    ntab_free(&r->cnames);
    if (r->has_view) PyBuffer_Release(&r->view);
    Py_XDECREF(r->names);
    Py_XDECREF(r->ids);
    Py_TYPE(r)->tp_free((PyObject *)r);
}

static PyObject *reader_release(ReaderObject *r, PyObject *unused) {
    (void)unused;
    if (r->has_view) {
        PyBuffer_Release(&r->view);
        r->has_view = 0;
    }
    Py_RETURN_NONE;
}

int reader_live(ReaderObject *r) {
    if (r->has_view) return 0;
    PyErr_SetString(PyExc_ValueError, "reader is released");
    return -1;
}

static PyMethodDef reader_methods[] = {
    {"lookup", (PyCFunction)(void (*)(void))reader_lookup, METH_FASTCALL,
     "lookup(target, source, time_ns) -> Transform"},
    {"lookup_full", (PyCFunction)reader_lookup_full, METH_VARARGS,
     "lookup_full(target, target_time, source, source_time, fixed) -> Transform"},
    {"can_transform", (PyCFunction)reader_can_transform, METH_VARARGS,
     "can_transform(target, source, time_ns) -> (bool, str)"},
    {"can_transform_full", (PyCFunction)reader_can_transform_full, METH_VARARGS,
     "can_transform_full(target, target_time, source, source_time, fixed) -> (bool, str)"},
    {"lookup_many", (PyCFunction)reader_lookup_many, METH_VARARGS,
     "lookup_many(target, source, stamps_int64, out_t_Nx3, out_q_Nx4) -> batched: bool"},
    {"transform_points", (PyCFunction)reader_transform_points, METH_VARARGS,
     "transform_points(target, source, stamps_int64 (1 or N), points_Nx3, out_Nx3) -> batched: bool"},
    {"all_frames_as_string", (PyCFunction)reader_all_frames_as_string, METH_NOARGS,
     "tf2's allFramesAsString (built by the core, text.c)"},
    {"all_frames_as_yaml", (PyCFunction)reader_all_frames_as_yaml, METH_NOARGS,
     "tf2's allFramesAsYAML, byte for byte (built by the core, text.c)"},
    {"frames", (PyCFunction)reader_frames, METH_NOARGS, "per-frame bookkeeping, in frame id order"},
    {"samples", (PyCFunction)reader_samples, METH_O, "samples(name) -> [(stamp, parent, t, q)], oldest first"},
    {"header", (PyCFunction)reader_header, METH_NOARGS, "the header fields as a dict"},
    {"frame_names", (PyCFunction)reader_names, METH_NOARGS, "frame names in id order"},
    {"state", (PyCFunction)reader_state, METH_NOARGS, "writer state word"},
    {"clock", (PyCFunction)reader_clock, METH_NOARGS, "(heartbeat_mono_ns, writer_time_ns, clock_kind)"},
    {"release", (PyCFunction)reader_release, METH_NOARGS, "drop the buffer; the reader is unusable after"},
    {"set_shared", (PyCFunction)reader_set_shared, METH_O,
     "set_shared(reader or None): answer lookups on this (local) reader together with that shared segment"},
    {"touch", (PyCFunction)reader_touch, METH_NOARGS,
     "touch(): the local data set changed (a frame got its first sample, or a clear)"},
    {"note_frames", (PyCFunction)reader_note_frames, METH_NOARGS,
     "note_frames(): frames this (local) store allocated since the last call come after the shared "
     "frames there are now (the Buffer's frame order)"},
    {"ordered_frame_names", (PyCFunction)reader_ordered_frame_names, METH_NOARGS,
     "every frame name lookups know, in the Buffer's order (tf2's id order)"},
    {"latest_common_time", (PyCFunction)reader_latest_common_time, METH_VARARGS,
     "latest_common_time(target, source) -> int ns (tf2 getLatestCommonTime)"},
    {"velocity", (PyCFunction)reader_velocity, METH_VARARGS,
     "velocity(tracking, observation, reference, (px, py, pz), reference_point_frame, time_ns, interval_ns)"
     " -> ((vx, vy, vz), (wx, wy, wz), stamp_ns)"},
    {"notify_word", (PyCFunction)reader_notify_word, METH_NOARGS, "the header's notify word"},
    {"wait_notify", (PyCFunction)reader_wait_notify, METH_VARARGS,
     "wait_notify(last, timeout_ns) -> word: sleep until the notify word differs from last"},
    {NULL}};

static PyGetSetDef reader_getset[] = {{"incarnation", (getter)reader_incarnation, NULL, NULL, NULL},
                                      {"shared", (getter)reader_shared, NULL, "the linked shared reader, or None", NULL},
                                      {NULL}};

PyTypeObject ReaderType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf._core.Reader",
    .tp_basicsize = sizeof(ReaderObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Reader(buffer): lookups over a mapped segment (read-only is enough).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)reader_init,
    .tp_dealloc = (destructor)reader_dealloc,
    .tp_methods = reader_methods,
    .tp_getset = reader_getset,
};
