/* shmtf._cloud: one rigid transform applied in place to the x, y, z fields of a PointCloud2's data.
 *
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
#include <stdint.h>
#include <string.h>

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
#define KERNEL(NAME, T)                                                                            \
    static void NAME(unsigned char *base, Py_ssize_t height, Py_ssize_t width, Py_ssize_t row_step, \
                     Py_ssize_t point_step, const Py_ssize_t off[3], const double m[12]) {          \
        for (Py_ssize_t r = 0; r < height; r++) {                                                  \
            unsigned char *row = base + r * row_step;                                              \
            for (Py_ssize_t c = 0; c < width; c++) {                                               \
                unsigned char *pt = row + c * point_step;                                          \
                T xs, ys, zs;                                                                      \
                memcpy(&xs, pt + off[0], sizeof(T));                                               \
                memcpy(&ys, pt + off[1], sizeof(T));                                               \
                memcpy(&zs, pt + off[2], sizeof(T));                                               \
                double x = (double)xs, y = (double)ys, z = (double)zs;                             \
                T ox = (T)(m[0] * x + m[1] * y + m[2] * z + m[9]);                                 \
                T oy = (T)(m[3] * x + m[4] * y + m[5] * z + m[10]);                                \
                T oz = (T)(m[6] * x + m[7] * y + m[8] * z + m[11]);                                \
                memcpy(pt + off[0], &ox, sizeof(T));                                               \
                memcpy(pt + off[1], &oy, sizeof(T));                                               \
                memcpy(pt + off[2], &oz, sizeof(T));                                               \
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

static PyMethodDef cloud_methods[] = {
    {"transform_xyz", transform_xyz, METH_VARARGS,
     "transform_xyz(data, height, width, row_step, point_step, (off_x, off_y, off_z), (size_x, size_y, "
     "size_z), swap, (r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz)): map the points' x, y, z "
     "in place"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef cloud_module = {
    PyModuleDef_HEAD_INIT, "shmtf._cloud", "In-place rigid transform of PointCloud2 coordinates.", -1,
    cloud_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__cloud(void) { return PyModule_Create(&cloud_module); }
