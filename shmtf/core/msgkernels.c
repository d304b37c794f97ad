/* shmtf._msgkernels: the C half of shmtf.tf2_sensor_msgs and shmtf.tf2_geometry_msgs.
 *
 * 1. transform_xyz: one rigid transform applied in place to the x, y, z fields of a PointCloud2's
 *    data.
 * 2. point_stamped: Buffer.transform()'s PointStamped, built from a shmtf.Transform and a point
 *    (the one call a node makes most).
 * 3. blank: a message without its __init__ (msgblank.h), for shmtf/_msgfast.py's conversions.
 *
 * transform_xyz:
 * shmtf.tf2_sensor_msgs copies the cloud's bytes, then calls transform_xyz on the copy: every
 * byte that is not x, y or z (other fields, padding between points and at the end of each row)
 * stays as it was. Each of x, y, z may be float32 or float64, at any offset inside the point,
 * little- or big-endian; reads and writes go through memcpy, so no alignment is assumed.
 *
 * The arithmetic is tf2_sensor_msgs's: coordinates are widened to double, then
 * out_i = R[i][0]*x + R[i][1]*y + R[i][2]*z + t[i] in that order (the build has no FMA
 * contraction), and the result is rounded back to the field's type.
 *
 * The caller (Python) checks the layout against the data length; this file checks it again, so
 * a wrong argument is a ValueError, never a write outside the buffer.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <stdint.h>
#include <string.h>

#include "msgblank.h"

static void swap_bytes(unsigned char *p, int n) {
    for (int i = 0; i < n / 2; i++) {
        unsigned char c = p[i];
        p[i] = p[n - 1 - i];
        p[n - 1 - i] = c;
    }
}

static double load(const unsigned char *p, int size, int swap) {
    unsigned char b[8];
    memcpy(b, p, (size_t)size);
    if (swap) swap_bytes(b, size);
    if (size == 4) {
        float f;
        memcpy(&f, b, 4);
        return (double)f;
    }
    double d;
    memcpy(&d, b, 8);
    return d;
}

static void store(unsigned char *p, int size, int swap, double v) {
    unsigned char b[8];
    if (size == 4) {
        float f = (float)v;
        memcpy(b, &f, 4);
    } else {
        memcpy(b, &v, 8);
    }
    if (swap) swap_bytes(b, size);
    memcpy(p, b, (size_t)size);
}

/* One kernel per common layout keeps the inner loop free of branches: all three float32 or all
 * three float64, native byte order. Anything else takes the general loop. */
/* The matrix and offsets are copied into locals first: the stores go through unsigned char
 * pointers, which may alias anything, so values read through m[] or off[] would be read again
 * after every store. */
#define KERNEL(NAME, T)                                                                            \
    static void NAME(unsigned char *base, Py_ssize_t height, Py_ssize_t width, Py_ssize_t row_step, \
                     Py_ssize_t point_step, const Py_ssize_t off[3], const double m[12]) {          \
        const double m0 = m[0], m1 = m[1], m2 = m[2], m3 = m[3], m4 = m[4], m5 = m[5];             \
        const double m6 = m[6], m7 = m[7], m8 = m[8], tx = m[9], ty = m[10], tz = m[11];           \
        const Py_ssize_t ox_ = off[0], oy_ = off[1], oz_ = off[2];                                 \
        for (Py_ssize_t r = 0; r < height; r++) {                                                  \
            unsigned char *row = base + r * row_step;                                              \
            for (Py_ssize_t c = 0; c < width; c++) {                                               \
                unsigned char *pt = row + c * point_step;                                          \
                T xs, ys, zs;                                                                      \
                memcpy(&xs, pt + ox_, sizeof(T));                                                  \
                memcpy(&ys, pt + oy_, sizeof(T));                                                  \
                memcpy(&zs, pt + oz_, sizeof(T));                                                  \
                double x = (double)xs, y = (double)ys, z = (double)zs;                             \
                T ox = (T)(m0 * x + m1 * y + m2 * z + tx);                                         \
                T oy = (T)(m3 * x + m4 * y + m5 * z + ty);                                         \
                T oz = (T)(m6 * x + m7 * y + m8 * z + tz);                                         \
                memcpy(pt + ox_, &ox, sizeof(T));                                                  \
                memcpy(pt + oy_, &oy, sizeof(T));                                                  \
                memcpy(pt + oz_, &oz, sizeof(T));                                                  \
            }                                                                                      \
        }                                                                                          \
    }

KERNEL(kernel_f32, float)
KERNEL(kernel_f64, double)

static void kernel_any(unsigned char *base, Py_ssize_t height, Py_ssize_t width, Py_ssize_t row_step,
                       Py_ssize_t point_step, const Py_ssize_t off[3], const int size[3], int swap,
                       const double m[12]) {
    for (Py_ssize_t r = 0; r < height; r++) {
        unsigned char *row = base + r * row_step;
        for (Py_ssize_t c = 0; c < width; c++) {
            unsigned char *pt = row + c * point_step;
            double x = load(pt + off[0], size[0], swap);
            double y = load(pt + off[1], size[1], swap);
            double z = load(pt + off[2], size[2], swap);
            store(pt + off[0], size[0], swap, m[0] * x + m[1] * y + m[2] * z + m[9]);
            store(pt + off[1], size[1], swap, m[3] * x + m[4] * y + m[5] * z + m[10]);
            store(pt + off[2], size[2], swap, m[6] * x + m[7] * y + m[8] * z + m[11]);
        }
    }
}

static PyObject *transform_xyz(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer data;
    Py_ssize_t height, width, row_step, point_step, off[3];
    int size[3], swap;
    double m[12];
    if (!PyArg_ParseTuple(args, "w*nnnn(nnn)(iii)p(dddddddddddd):transform_xyz", &data, &height, &width,
                          &row_step, &point_step, &off[0], &off[1], &off[2], &size[0], &size[1], &size[2],
                          &swap, &m[0], &m[1], &m[2], &m[3], &m[4], &m[5], &m[6], &m[7], &m[8], &m[9], &m[10],
                          &m[11]))
        return NULL;
    const char *why = NULL;
    if (height < 0 || width < 0 || row_step < 0 || point_step < 0) why = "negative size or step";
    for (int i = 0; i < 3 && !why; i++) {
        if (size[i] != 4 && size[i] != 8) why = "x, y and z must be 4- or 8-byte floats";
        else if (off[i] < 0 || off[i] > point_step - size[i]) why = "a coordinate lies outside its point";
    }
    if (!why && height > 0 && width > 0) {
        /* the bytes touched end at (height - 1) * row_step + width * point_step */
        Py_ssize_t row_len, rows_before, end;
        if (__builtin_mul_overflow(width, point_step, &row_len) ||
            __builtin_mul_overflow(height - 1, row_step, &rows_before) ||
            __builtin_add_overflow(rows_before, row_len, &end) || end > data.len)
            why = "the points do not fit in the data (width, height, point_step, row_step)";
        else if (height > 1 && row_step < row_len)
            why = "row_step is shorter than a row of points (width * point_step)";
    }
    if (why) {
        PyBuffer_Release(&data);
        PyErr_SetString(PyExc_ValueError, why);
        return NULL;
    }
    unsigned char *base = (unsigned char *)data.buf;
    Py_BEGIN_ALLOW_THREADS;
    if (!swap && size[0] == 4 && size[1] == 4 && size[2] == 4)
        kernel_f32(base, height, width, row_step, point_step, off, m);
    else if (!swap && size[0] == 8 && size[1] == 8 && size[2] == 8)
        kernel_f64(base, height, width, row_step, point_step, off, m);
    else
        kernel_any(base, height, width, row_step, point_step, off, size, swap, m);
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&data);
    Py_RETURN_NONE;
}

/* ---- point_stamped: a geometry_msgs/PointStamped from a shmtf.Transform and a point ----
 *
 * tf2_geometry_msgs' arithmetic: the quaternion's matrix with the factor 2/|q|^2 (identity below
 * DBL_EPSILON in squared norm), then R p + t, every operation in the order of
 * shmtf/_rotation.py and shmtf/tf2_geometry_msgs.py (same doubles, no contraction), so the
 * result is bit for bit that of the Python code. The messages are made without their __init__
 * (msgblank.h): instances of the classes registered by set_point_classes, their slots set
 * directly. */

enum { K_PS, K_HEADER, K_TIME, K_POINT, K_N };
static PyObject *CLS[K_N];
static PyObject *CHECK_VALUE[K_N]; /* the class's _check_fields value (msgblank.h), or NULL: no such slot */
static PyObject *S_check, *S_header, *S_point, *S_stamp, *S_frame_id, *S_sec, *S_nanosec, *S_x, *S_y, *S_z,
    *S_reduce;

/* The _check_fields value of each class blank() has built, by class (NO_SLOT: none). */
static PyObject *CHECKS, *NO_SLOT;

/* The _check_fields value of `cls` (borrowed; NULL with no error: no such slot), cached. */
static int cached_check(PyObject *cls, PyObject **check) {
    PyObject *v = PyDict_GetItemWithError(CHECKS, cls);
    if (!v) {
        if (PyErr_Occurred()) return -1;
        PyObject *found;
        if (msgblank_check_value(cls, &found) < 0) return -1;
        int rc = PyDict_SetItem(CHECKS, cls, found ? found : NO_SLOT);
        Py_XDECREF(found);
        if (rc < 0) return -1;
        v = PyDict_GetItemWithError(CHECKS, cls);
        if (!v) return -1;
    }
    *check = v == NO_SLOT ? NULL : v;
    return 0;
}

/* blank(cls): an instance of message class cls without running its __init__, every field unset
 * but _check_fields (msgblank.h). */
static PyObject *blank(PyObject *self, PyObject *cls) {
    (void)self;
    PyObject *check;
    if (!PyType_Check(cls)) {
        PyErr_Format(PyExc_TypeError, "blank() takes a message class, not %.100s", Py_TYPE(cls)->tp_name);
        return NULL;
    }
    if (cached_check(cls, &check) < 0) return NULL;
    return msgblank_new((PyTypeObject *)cls, check, S_check);
}

/* check_fields(cls): the _check_fields value blank(cls) sets, None when cls has no such slot. */
static PyObject *check_fields(PyObject *self, PyObject *cls) {
    (void)self;
    PyObject *check;
    if (!PyType_Check(cls)) {
        PyErr_Format(PyExc_TypeError, "check_fields() takes a message class, not %.100s", Py_TYPE(cls)->tp_name);
        return NULL;
    }
    if (cached_check(cls, &check) < 0) return NULL;
    return Py_NewRef(check ? check : Py_None);
}

static PyObject *set_point_classes(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *c[K_N], *check[K_N];
    if (!PyArg_ParseTuple(args, "O!O!O!O!:set_point_classes", &PyType_Type, &c[0], &PyType_Type, &c[1],
                          &PyType_Type, &c[2], &PyType_Type, &c[3]))
        return NULL;
    for (int i = 0; i < K_N; i++)
        if (cached_check(c[i], &check[i]) < 0) return NULL;
    for (int i = 0; i < K_N; i++) {
        Py_XSETREF(CLS[i], Py_NewRef(c[i]));
        Py_XSETREF(CHECK_VALUE[i], Py_XNewRef(check[i]));
    }
    Py_RETURN_NONE;
}

static PyObject *msg_new(int k) { return msgblank_new((PyTypeObject *)CLS[k], CHECK_VALUE[k], S_check); }

static int set_steal(PyObject *o, PyObject *name, PyObject *v) {
    if (!v) return -1;
    int rc = PyObject_SetAttr(o, name, v);
    Py_DECREF(v);
    return rc;
}

static PyObject *point_stamped(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *transform;
    double x, y, z;
    if (!PyArg_ParseTuple(args, "Oddd:point_stamped", &transform, &x, &y, &z)) return NULL;
    if (!CLS[0]) {
        PyErr_SetString(PyExc_RuntimeError, "point_stamped: set_point_classes was not called");
        return NULL;
    }
    /* the Transform's constructor arguments: (type, ((tx, ty, tz), (qx, qy, qz, qw), stamp, frame, child)) */
    PyObject *red = PyObject_CallMethodNoArgs(transform, S_reduce);
    if (!red) return NULL;
    PyObject *cls, *frame, *child;
    double t[3], q[4];
    long long stamp;
    int ok = PyArg_ParseTuple(red, "O((ddd)(dddd)LUO):point_stamped", &cls, &t[0], &t[1], &t[2], &q[0], &q[1], &q[2],
                              &q[3], &stamp, &frame, &child);
    if (!ok) {
        Py_DECREF(red);
        return NULL;
    }
    Py_INCREF(frame);
    Py_DECREF(red);

    double qx = q[0], qy = q[1], qz = q[2], qw = q[3];
    double m[9];
    double nq = qw * qw + qx * qx + qy * qy + qz * qz;
    if (nq < DBL_EPSILON) {
        const double id[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        memcpy(m, id, sizeof m);
    } else {
        double sx = qx * 2.0 / nq, sy = qy * 2.0 / nq, sz = qz * 2.0 / nq;
        double wx = sx * qw, wy = sy * qw, wz = sz * qw;
        double xx = sx * qx, xy = sy * qx, xz = sz * qx;
        double yy = sy * qy, yz = sz * qy, zz = sz * qz;
        m[0] = 1.0 - (yy + zz), m[1] = xy - wz, m[2] = xz + wy;
        m[3] = xy + wz, m[4] = 1.0 - (xx + zz), m[5] = yz - wx;
        m[6] = xz - wy, m[7] = yz + wx, m[8] = 1.0 - (xx + yy);
    }
    double ox = m[0] * x + m[1] * y + m[2] * z + t[0];
    double oy = m[3] * x + m[4] * y + m[5] * z + t[1];
    double oz = m[6] * x + m[7] * y + m[8] * z + t[2];

    long long sec = stamp / 1000000000LL, nsec = stamp % 1000000000LL;
    if (nsec < 0) { /* floor division, as divmod */
        nsec += 1000000000LL;
        sec -= 1;
    }
    PyObject *ps = msg_new(K_PS), *hd = msg_new(K_HEADER), *tm = msg_new(K_TIME), *pt = msg_new(K_POINT);
    PyObject *res = NULL;
    if (!ps || !hd || !tm || !pt) goto out;
    if (set_steal(tm, S_sec, PyLong_FromLongLong(sec)) < 0 || set_steal(tm, S_nanosec, PyLong_FromLongLong(nsec)) < 0 ||
        PyObject_SetAttr(hd, S_stamp, tm) < 0 || PyObject_SetAttr(hd, S_frame_id, frame) < 0 ||
        set_steal(pt, S_x, PyFloat_FromDouble(ox)) < 0 || set_steal(pt, S_y, PyFloat_FromDouble(oy)) < 0 ||
        set_steal(pt, S_z, PyFloat_FromDouble(oz)) < 0 || PyObject_SetAttr(ps, S_header, hd) < 0 ||
        PyObject_SetAttr(ps, S_point, pt) < 0)
        goto out;
    res = Py_NewRef(ps);
out:
    Py_DECREF(frame);
    Py_XDECREF(ps);
    Py_XDECREF(hd);
    Py_XDECREF(tm);
    Py_XDECREF(pt);
    return res;
}

static PyMethodDef convert_methods[] = {
    {"transform_xyz", transform_xyz, METH_VARARGS,
     "transform_xyz(data, height, width, row_step, point_step, (off_x, off_y, off_z), (size_x, size_y, "
     "size_z), swap, (r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz)): map the points' x, y, z "
     "in place"},
    {"set_point_classes", set_point_classes, METH_VARARGS,
     "set_point_classes(PointStamped, Header, Time, Point): the classes point_stamped builds"},
    {"blank", blank, METH_O,
     "blank(cls): an instance of message class cls without its __init__, no field set but _check_fields"},
    {"check_fields", check_fields, METH_O,
     "check_fields(cls): the _check_fields value blank(cls) sets (a default instance's), None: no such slot"},
    {"point_stamped", point_stamped, METH_VARARGS,
     "point_stamped(transform, x, y, z): PointStamped of transform applied to (x, y, z), with the transform's "
     "frame_id and stamp"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef msgkernels_module = {
    PyModuleDef_HEAD_INIT, "shmtf._msgkernels", "The C half of shmtf's tf2_geometry_msgs and tf2_sensor_msgs.", -1,
    convert_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__msgkernels(void) {
    struct {
        PyObject **slot;
        const char *text;
    } names[] = {{&S_check, "_check_fields"}, {&S_header, "_header"}, {&S_point, "_point"}, {&S_stamp, "_stamp"},
                 {&S_frame_id, "_frame_id"},  {&S_sec, "_sec"},       {&S_nanosec, "_nanosec"}, {&S_x, "_x"},
                 {&S_y, "_y"},                {&S_z, "_z"},           {&S_reduce, "__reduce__"}};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        *names[i].slot = PyUnicode_InternFromString(names[i].text);
        if (!*names[i].slot) return NULL;
    }
    if (!(CHECKS = PyDict_New()) || !(NO_SLOT = PyObject_CallNoArgs((PyObject *)&PyBaseObject_Type))) return NULL;
    return PyModule_Create(&msgkernels_module);
}
