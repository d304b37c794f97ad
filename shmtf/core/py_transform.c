/*
 * shmtf._core.Transform: a looked-up transform, with its translation and rotation as numpy
 * arrays made on first use.
 */
#include "py_core.h"

#define PY_ARRAY_UNIQUE_SYMBOL SHMTF_NUMPY_API
#define NO_IMPORT_ARRAY
#include <numpy/arrayobject.h>

static void transform_dealloc(TransformObject *o) {
    Py_XDECREF(o->frame_id);
    Py_XDECREF(o->child_frame_id);
    Py_XDECREF(o->t_arr);
    Py_XDECREF(o->q_arr);
    PyObject_Free(o);
}

static int read_doubles(PyObject *seq, double *out, Py_ssize_t n, const char *what) {
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have %zd elements", what, n);
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static PyObject *transform_tp_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"translation", "rotation", "stamp_ns", "frame_id", "child_frame_id", NULL};
    PyObject *tr, *rot, *stamp_o = NULL, *fid = NULL, *cid = NULL;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "OO|OUU", kwlist, &tr, &rot, &stamp_o, &fid, &cid)) return NULL;
    (void)type;
    xform_t x;
    int64_t stamp = 0;
    if (read_doubles(tr, x.t, 3, "translation") < 0 || read_doubles(rot, x.q, 4, "rotation") < 0) return NULL;
    if (stamp_o && parse_stamp(stamp_o, &stamp, "stamp_ns") < 0) return NULL;
    PyObject *empty = PyUnicode_FromString("");
    PyObject *res = transform_new_from(&x, stamp, fid ? fid : empty, cid ? cid : empty);
    Py_DECREF(empty);
    return res;
}

static PyObject *vec_array(const double *v, npy_intp n) {
    PyObject *a = PyArray_SimpleNew(1, &n, NPY_FLOAT64);
    if (a) memcpy(PyArray_DATA((PyArrayObject *)a), v, (size_t)n * sizeof(double));
    return a;
}

static PyObject *transform_translation(TransformObject *o, void *c) {
    (void)c;
    if (!o->t_arr && !(o->t_arr = vec_array(o->t, 3))) return NULL;
    Py_INCREF(o->t_arr);
    return o->t_arr;
}
static PyObject *transform_rotation(TransformObject *o, void *c) {
    (void)c;
    if (!o->q_arr && !(o->q_arr = vec_array(o->q, 4))) return NULL;
    Py_INCREF(o->q_arr);
    return o->q_arr;
}
static PyObject *transform_stamp(TransformObject *o, void *c) {
    (void)c;
    return PyLong_FromLongLong(o->stamp);
}
static PyObject *transform_frame_id(TransformObject *o, void *c) {
    (void)c;
    Py_INCREF(o->frame_id);
    return o->frame_id;
}
static PyObject *transform_child(TransformObject *o, void *c) {
    (void)c;
    Py_INCREF(o->child_frame_id);
    return o->child_frame_id;
}

static PyObject *transform_as_matrix(TransformObject *o, PyObject *unused) {
    (void)unused;
    xform_t x;
    xform_from_tq(&x, o->t, o->q);
    npy_intp dims[2] = {4, 4};
    PyObject *a = PyArray_ZEROS(2, dims, NPY_FLOAT64, 0);
    if (!a) return NULL;
    double *d = PyArray_DATA((PyArrayObject *)a);
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) d[i * 4 + j] = x.m[i * 3 + j];
        d[i * 4 + 3] = o->t[i];
    }
    d[15] = 1.0;
    return a;
}

static PyObject *transform_repr(TransformObject *o) {
    char buf[512];
    snprintf(buf, sizeof buf, "translation=[%.9g, %.9g, %.9g], rotation=[%.9g, %.9g, %.9g, %.9g], stamp_ns=%lld",
             o->t[0], o->t[1], o->t[2], o->q[0], o->q[1], o->q[2], o->q[3], (long long)o->stamp);
    return PyUnicode_FromFormat("Transform(frame_id=%R, child_frame_id=%R, %s)", o->frame_id, o->child_frame_id,
                                buf);
}

static PyObject *transform_reduce(TransformObject *o, PyObject *unused) {
    (void)unused;
    return Py_BuildValue("O((ddd)(dddd)LOO)", (PyObject *)Py_TYPE(o), o->t[0], o->t[1], o->t[2], o->q[0], o->q[1],
                         o->q[2], o->q[3], (long long)o->stamp, o->frame_id, o->child_frame_id);
}

static PyGetSetDef transform_getset[] = {
    {"translation", (getter)transform_translation, NULL, "(3,) float64: x, y, z in metres", NULL},
    {"rotation", (getter)transform_rotation, NULL, "(4,) float64 unit quaternion x, y, z, w", NULL},
    {"stamp_ns", (getter)transform_stamp, NULL, "time of the transform, integer nanoseconds", NULL},
    {"frame_id", (getter)transform_frame_id, NULL, "target frame: the frame the result maps points into", NULL},
    {"child_frame_id", (getter)transform_child, NULL, "source frame: the frame the points are given in", NULL},
    {NULL}};

static PyMethodDef transform_methods[] = {
    {"as_matrix", (PyCFunction)transform_as_matrix, METH_NOARGS,
     "4x4 homogeneous matrix that maps points in child_frame_id into frame_id."},
    {"__reduce__", (PyCFunction)transform_reduce, METH_NOARGS, NULL},
    {NULL}};

PyTypeObject TransformType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "shmtf.Transform",
    .tp_basicsize = sizeof(TransformObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A rigid transform from child_frame_id (source) into frame_id (target) at stamp_ns.\n\n"
              "Transform(translation, rotation, stamp_ns=0, frame_id='', child_frame_id='')",
    .tp_new = transform_tp_new,
    .tp_dealloc = (destructor)transform_dealloc,
    .tp_repr = (reprfunc)transform_repr,
    .tp_getset = transform_getset,
    .tp_methods = transform_methods,
};
