/*
 * shmtf._core.Reader's tf2_py extras: the BufferCore entry points that need the walk itself
 * (getLatestCommonTime, lookupVelocity).
 */
#include "py_core.h"

#include <float.h>
#include <math.h>
#include <string.h>

/* ---- tf2_py BufferCore entry points that need the walk itself ---- */

static PyObject *E_Transform; /* tf2.TransformException, fetched on first use */

/* get_latest_common_time(target, source) -> int ns, as tf2_py (which wraps it in rclpy Time) */
static PyObject *latest_common_time_once(ReaderObject *r, PyObject *args);
static PyObject *velocity_once(ReaderObject *r, PyObject *args);

PyObject *reader_latest_common_time(ReaderObject *r, PyObject *args) {
    for (int64_t since = 0;;) {
        PyObject *res = latest_common_time_once(r, args);
        if (res || !contended_again(r, &since)) return res;
    }
}

PyObject *reader_velocity(ReaderObject *r, PyObject *args) {
    for (int64_t since = 0;;) {
        PyObject *res = velocity_once(r, args);
        if (res || !contended_again(r, &since)) return res;
    }
}

static PyObject *latest_common_time_once(ReaderObject *r, PyObject *args) {
    PyObject *target, *source;
    if (!PyArg_ParseTuple(args, "OO", &target, &source)) return NULL;
    if (reader_check_state(r) < 0) return NULL;
    uint32_t tid = validate_frame(r, target, "get_latest_common_time");
    if (!tid) return NULL;
    uint32_t sid = validate_frame(r, source, "get_latest_common_time");
    if (!sid) return NULL;
    walk_ctx_t ctx, lctx;
    reader_walk_init(r, &ctx, &lctx);
    walk_err_t err;
    int64_t time = 0;
    if (shmtf_latest_common_time(&ctx, tid, sid, &time, &err) == WALK_OK) return PyLong_FromLongLong(time);
    if (err.code == WALK_CORRUPT || err.code == WALK_CONTENDED) {
        raise_walk(r, &err, tid, sid);
        return NULL;
    }
    if (!E_Transform) {
        PyObject *errors = PyImport_ImportModule("shmtf.errors");
        if (!errors) return NULL;
        E_Transform = PyObject_GetAttrString(errors, "TransformException");
        Py_DECREF(errors);
        if (!E_Transform) return NULL;
    }
    PyObject *cls;
    PyObject *m = walk_message(r, &err, tid, sid, &cls);
    if (m) {
        PyErr_SetObject(E_Transform, m); /* tf2_py raises the base class here, with tf2's text */
        Py_DECREF(m);
    }
    return NULL;
}

/* tf2 durationToSec / timeToSec: whole seconds (int32, as tf2) + 1e-9 * the nanoseconds left. */
static double tf2_to_sec(int64_t ns) {
    int32_t nsec = (int32_t)(ns % 1000000000LL);
    int32_t sec = (int32_t)((ns - nsec) / 1000000000LL);
    return (double)sec + 1e-9 * (double)nsec;
}

/* tf2 timeFromSec (durationFromSec). */
static int64_t tf2_from_sec(double t) {
    int32_t sec = (int32_t)floor(t);
    int32_t nsec = (int32_t)round((t - sec) * 1e9);
    sec += nsec / 1000000000;
    nsec %= 1000000000;
    return (int64_t)sec * 1000000000LL + nsec;
}

static void mat_vec(const double m[9], const double v[3], double out[3]) {
    for (int i = 0; i < 3; i++) out[i] = m[i * 3 + 0] * v[0] + m[i * 3 + 1] * v[1] + m[i * 3 + 2] * v[2];
}

/* tf2 Matrix3x3::inverse */
static void mat_inverse(const double m[9], double out[9]) {
#define M(r, c) m[(r) * 3 + (c)]
#define COFAC(r1, c1, r2, c2) (M(r1, c1) * M(r2, c2) - M(r1, c2) * M(r2, c1))
    double co[3] = {COFAC(1, 1, 2, 2), COFAC(1, 2, 2, 0), COFAC(1, 0, 2, 1)};
    double det = M(0, 0) * co[0] + M(0, 1) * co[1] + M(0, 2) * co[2];
    double s = 1.0 / det;
    double v[9] = {co[0] * s, COFAC(0, 2, 2, 1) * s, COFAC(0, 1, 1, 2) * s,
                   co[1] * s, COFAC(0, 0, 2, 2) * s, COFAC(0, 2, 1, 0) * s,
                   co[2] * s, COFAC(0, 1, 2, 0) * s, COFAC(0, 0, 1, 1) * s};
    memcpy(out, v, sizeof v);
#undef COFAC
#undef M
}

/*
 * tf2 BufferCore::lookupVelocity(tracking, observation, reference, reference_point,
 * reference_point_frame, time, averaging_interval), operation for operation.
 * velocity(tracking, observation, reference, (px, py, pz), reference_point_frame, time_ns,
 * interval_ns) -> ((vx, vy, vz), (wx, wy, wz), stamp_ns)
 */
static PyObject *velocity_once(ReaderObject *r, PyObject *args) {
    PyObject *tracking, *observation, *reference, *ref_point_frame, *time_o, *interval_o;
    double p[3];
    if (!PyArg_ParseTuple(args, "UUU(ddd)UOO", &tracking, &observation, &reference, &p[0], &p[1], &p[2],
                          &ref_point_frame, &time_o, &interval_o))
        return NULL;
    int64_t time_ns, interval_ns;
    if (reader_check_state(r) < 0 || parse_stamp(time_o, &time_ns, "time") < 0 ||
        parse_stamp(interval_o, &interval_ns, "averaging_interval") < 0)
        return NULL;
    walk_ctx_t ctx, lctx;
    reader_walk_init(r, &ctx, &lctx);
    /* the latest common time of observation and tracking; 0 when either is unknown or it fails */
    int64_t latest = 0;
    long oid = reader_find(r, observation), tid = oid < 0 ? -1 : reader_find(r, tracking);
    if (oid < 0 || tid < 0) return NULL;
    if (oid > 0 && tid > 0) {
        walk_err_t err;
        int64_t t = 0;
        if (shmtf_latest_common_time(&ctx, (uint32_t)oid, (uint32_t)tid, &t, &err) == WALK_OK) latest = t;
    }
    double time_s = tf2_to_sec(time_ns);
    double interval_s = (double)interval_ns / 1e9;
    double a = time_s + interval_s * 0.5, b = tf2_to_sec(latest);
    double end_time = b < a ? b : a;
    double lo = 0.00001 + interval_s;
    double start_time = (lo < end_time ? end_time : lo) - interval_s;
    double corrected = end_time - start_time;
    xform_t start, end, inv, orig, desired;
    if (lookup_leg(r, &ctx, observation, tracking, tf2_from_sec(start_time), &start) < 0 ||
        lookup_leg(r, &ctx, observation, tracking, tf2_from_sec(end_time), &end) < 0)
        return NULL;
    double sinv[9], temp[9], q[4];
    mat_inverse(start.m, sinv);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            temp[i * 3 + j] = sinv[i * 3 + 0] * end.m[0 * 3 + j] + sinv[i * 3 + 1] * end.m[1 * 3 + j] +
                              sinv[i * 3 + 2] * end.m[2 * 3 + j];
    quat_from_matrix(temp, q);
    double axis[3] = {1.0, 0.0, 0.0};
    double s_squared = 1.0 - pow(q[3], 2.0);
    if (!(s_squared < 10.0 * DBL_EPSILON)) {
        double s = sqrt(s_squared);
        axis[0] = q[0] / s;
        axis[1] = q[1] / s;
        axis[2] = q[2] / s;
    }
    double w = q[3] < -1.0 ? -1.0 : q[3] > 1.0 ? 1.0 : q[3];
    double ang = 2.0 * acos(w);
    double o[3];
    mat_vec(start.m, axis, o);
    double twist_vel[3], twist_rot[3];
    for (int i = 0; i < 3; i++) twist_vel[i] = (end.t[i] - start.t[i]) / corrected;
    double k = ang / corrected;
    for (int i = 0; i < 3; i++) twist_rot[i] = o[i] * k;
    int64_t at = tf2_from_sec(time_s);
    if (lookup_leg(r, &ctx, reference, tracking, at, &inv) < 0) return NULL;
    double out_rot[3], out_vel[3], bv[3];
    mat_vec(inv.m, twist_rot, out_rot);
    mat_vec(inv.m, twist_vel, bv);
    double cr[3] = {inv.t[1] * out_rot[2] - inv.t[2] * out_rot[1], inv.t[2] * out_rot[0] - inv.t[0] * out_rot[2],
                    inv.t[0] * out_rot[1] - inv.t[1] * out_rot[0]};
    for (int i = 0; i < 3; i++) out_vel[i] = bv[i] + cr[i];
    static const double zero[3] = {0.0, 0.0, 0.0};
    double rp_orig[3], rp_desired[3];
    if (lookup_leg(r, &ctx, reference, tracking, at, &orig) < 0 ||
        lookup_leg(r, &ctx, reference, ref_point_frame, at, &desired) < 0)
        return NULL;
    xform_apply(&orig, zero, rp_orig);
    xform_apply(&desired, p, rp_desired);
    for (int i = 0; i < 3; i++) out_vel[i] = out_vel[i] + out_rot[i] * (rp_desired[i] - rp_orig[i]);
    int64_t stamp = tf2_from_sec(start_time + interval_s * 0.5);
    return Py_BuildValue("((ddd)(ddd)L)", out_vel[0], out_vel[1], out_vel[2], out_rot[0], out_rot[1], out_rot[2],
                         (long long)stamp);
}
