/*
 * tf2's arithmetic, shared by the scalar lookup (lookup.c) and the batch kernel (batch.c).
 *
 * Every function here is inline and does its operations in tf2's order, so that a batch
 * lookup gives bit for bit the result of the same lookup done alone (the build forbids FMA
 * contraction, so a vectorised copy rounds exactly as the scalar one does).
 */
#ifndef SHMTF_TFMATH_H
#define SHMTF_TFMATH_H

#include <math.h>
#include <stdint.h>
#include <string.h>

static inline void quat_mul(const double a[4], const double b[4], double out[4]) {
    double r[4];
    r[0] = a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1];
    r[1] = a[3] * b[1] + a[1] * b[3] + a[2] * b[0] - a[0] * b[2];
    r[2] = a[3] * b[2] + a[2] * b[3] + a[0] * b[1] - a[1] * b[0];
    r[3] = a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2];
    for (int i = 0; i < 4; i++) out[i] = r[i];
}

/*
 * tf2 quatRotate(q, v) = (q * v) * q.inverse(), where inverse() is the conjugate, expanded:
 * (w^2 - |u|^2) v + 2 (u.v) u + 2 w (u x v) with u = (x, y, z). Algebraically identical for any
 * q (tf2 does not renormalize, so a slightly non-unit q scales v by |q|^2 in both), in about
 * half the operations; results agree with tf2's two products to rounding.
 */
static inline void quat_rotate(const double q[4], const double v[3], double out[3]) {
    double x = q[0], y = q[1], z = q[2], w = q[3];
    double uv = x * v[0] + y * v[1] + z * v[2];
    double k = w * w - (x * x + y * y + z * z);
    double cx = y * v[2] - z * v[1], cy = z * v[0] - x * v[2], cz = x * v[1] - y * v[0];
    out[0] = k * v[0] + 2.0 * (uv * x + w * cx);
    out[1] = k * v[1] + 2.0 * (uv * y + w * cy);
    out[2] = k * v[2] + 2.0 * (uv * z + w * cz);
}

/* tf2 Matrix3x3::setRotation */
static inline void matrix_from_quat(const double q[4], double m[9]) {
    double d = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    double s = 2.0 / d;
    double xs = q[0] * s, ys = q[1] * s, zs = q[2] * s;
    double wx = q[3] * xs, wy = q[3] * ys, wz = q[3] * zs;
    double xx = q[0] * xs, xy = q[0] * ys, xz = q[0] * zs;
    double yy = q[1] * ys, yz = q[1] * zs, zz = q[2] * zs;
    m[0] = 1.0 - (yy + zz); m[1] = xy - wz;         m[2] = xz + wy;
    m[3] = xy + wz;         m[4] = 1.0 - (xx + zz); m[5] = yz - wx;
    m[6] = xz - wy;         m[7] = yz + wx;         m[8] = 1.0 - (xx + yy);
}

/* tf2 Matrix3x3::getRotation */
static inline void quat_from_matrix(const double m[9], double q[4]) {
    double trace = m[0] + m[4] + m[8];
    double temp[4];
    if (trace > 0.0) {
        double s = sqrt(trace + 1.0);
        temp[3] = s * 0.5;
        s = 0.5 / s;
        temp[0] = (m[7] - m[5]) * s;
        temp[1] = (m[2] - m[6]) * s;
        temp[2] = (m[3] - m[1]) * s;
    } else {
        int i = m[0] < m[4] ? (m[4] < m[8] ? 2 : 1) : (m[0] < m[8] ? 2 : 0);
        int j = (i + 1) % 3;
        int k = (i + 2) % 3;
        double s = sqrt(m[i * 3 + i] - m[j * 3 + j] - m[k * 3 + k] + 1.0);
        temp[i] = s * 0.5;
        s = 0.5 / s;
        temp[3] = (m[k * 3 + j] - m[j * 3 + k]) * s;
        temp[j] = (m[j * 3 + i] + m[i * 3 + j]) * s;
        temp[k] = (m[k * 3 + i] + m[i * 3 + k]) * s;
    }
    for (int i = 0; i < 4; i++) q[i] = temp[i];
}

/* The sine series' last Horner steps, shared by its two lengths below: p is the sum so far,
 * down to the 1/9! coefficient, in powers of x2 = x * x. */
static inline double sin_tail(double x, double x2, double p) {
    p = p * x2 - 1.0 / 5040.0;                    /* 1/7! */
    p = p * x2 + 1.0 / 120.0;                     /* 1/5! */
    p = p * x2 - 1.0 / 6.0;                       /* 1/3! */
    return x + x * x2 * p;
}

/*
 * sin(x) for |x| <= 0.5 by its Taylor series to x^17 (truncation error below 1e-21, so the
 * result is within an ulp or two of libm's); slerp between neighbouring samples lives here.
 * Branch-free, so that the batch kernel can run it on a vector of stamps.
 */
static inline double sin_taylor(double x) {
    double x2 = x * x;
    double p = 1.0 / 355687428096000.0;           /* 1/17! */
    p = p * x2 - 1.0 / 1307674368000.0;           /* 1/15! */
    p = p * x2 + 1.0 / 6227020800.0;              /* 1/13! */
    p = p * x2 - 1.0 / 39916800.0;                /* 1/11! */
    p = p * x2 + 1.0 / 362880.0;                  /* 1/9! */
    return sin_tail(x, x2, p);
}

#define SIN_TAYLOR_MAX 0.5 /* sin_taylor is exact enough up to here */

/*
 * The same series to x^9, for |x| <= 1/16, where the terms left out are below 3e-20 of the
 * result. Neighbouring samples of a frame are nearly always this close (a slerp angle of
 * 1/16 rad between two samples is 7 degrees of rotation), and it is half the work.
 */
static inline double sin_short(double x) { return sin_tail(x, x * x, 1.0 / 362880.0 /* 1/9! */); }

#define SIN_SHORT_MAX 0.0625 /* sin_short is exact enough up to here */

/* The sine of the series' range: the short one near zero, the long one beyond. */
static inline double sin_series(double x) {
    return x <= SIN_SHORT_MAX && x >= -SIN_SHORT_MAX ? sin_short(x) : sin_taylor(x);
}

/* The sine slerp uses: the series near zero, libm beyond. */
static inline double sin_slerp(double x) {
    if (x > SIN_TAYLOR_MAX || x < -SIN_TAYLOR_MAX) return sin(x);
    return sin_series(x);
}

/* Which sine serves every angle up to theta: what the batch kernel runs a leg with. */
enum { SIN_LEVEL_SHORT, SIN_LEVEL_SERIES, SIN_LEVEL_LIBM };
static inline int sin_level(double theta) {
    return theta <= SIN_SHORT_MAX ? SIN_LEVEL_SHORT : theta <= SIN_TAYLOR_MAX ? SIN_LEVEL_SERIES : SIN_LEVEL_LIBM;
}

/* tf2 TimeCache::interpolate's two formulas, for one component: lerp and slerp. */
static inline double lerp1(double s, double ratio, double a, double b) { return s * a + ratio * b; }
static inline double slerp1(double a, double b, double s0, double s1, double sign, double inv_sin) {
    return (a * s0 + sign * b * s1) * inv_sin;
}
/* slerp1 given sign * b (exact, the sign being +-1): the same operations, so the same result. */
static inline double slerp1_signed(double a, double sb, double s0, double s1, double inv_sin) {
    return (a * s0 + sb * s1) * inv_sin;
}

/* tf2 Quaternion::slerp constants: theta = angleShortestPath / 2, with tf2Acos clamping. */
/* Its three steps, which a batch runs as three loops over many brackets (the acos calls then
 * overlap with the arithmetic of other brackets instead of stalling on it). */
static inline double slerp_cos(const double a[4], const double b[4], double *sign) {
    double dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
    double s = sqrt((a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + a[3] * a[3]) *
                    (b[0] * b[0] + b[1] * b[1] + b[2] * b[2] + b[3] * b[3]));
    double x = (dot < 0 ? -dot : dot) / s;
    if (x < -1.0) x = -1.0;
    if (x > 1.0) x = 1.0;
    *sign = dot < 0 ? -1.0 : 1.0;
    return x;
}

/*
 * acos(x) for x in [ACOS_SERIES_MIN, 1]: 2 asin(sqrt((1 - x) / 2)), with asin(y) = y + y z P(z),
 * z = y^2 <= 1/64, P asin's Taylor series to z^8 (the terms left out are below 1e-20 of the
 * result). sqrt(z) is split as hi + lo, hi with a square that is exact, so that its rounding
 * does not add to the series'. Against glibc's acos: one ulp apart in 1 of 1,000 arguments,
 * and then nearer the true value 9 times in 10. Branch-free, so that it vectorises. Slerp
 * between neighbouring samples (theta up to 0.25 rad) lives here.
 */
#define ACOS_SERIES_MIN 0.96875
static inline double acos_series(double x) {
    double z = (1.0 - x) * 0.5; /* exact for x in [0.5, 1] */
    double y = sqrt(z);
    uint64_t bits;
    memcpy(&bits, &y, sizeof bits);
    bits &= UINT64_C(0xFFFFFFFF00000000); /* 21 significant bits: hi * hi is exact */
    double hi;
    memcpy(&hi, &bits, sizeof hi);
    double lo = (z - hi * hi) / (y + hi); /* y - hi, to the last bit */
    double p = 12155.0 / 1245184.0;
    p = p * z + 6435.0 / 557056.0;
    p = p * z + 143.0 / 10240.0;
    p = p * z + 231.0 / 13312.0;
    p = p * z + 63.0 / 2816.0;
    p = p * z + 35.0 / 1152.0;
    p = p * z + 5.0 / 112.0;
    p = p * z + 3.0 / 40.0;
    p = p * z + 1.0 / 6.0;
    double r = 2.0 * (hi + (lo + y * z * p));
    return x == 1.0 ? 0.0 : r; /* z = 0: lo is 0 / 0 */
}

/* tf2's theta from the clamped cosine x, for x >= ACOS_SERIES_MIN: the series alone, branch-free
 * (the batch plan runs it in a vector loop). */
static inline double slerp_theta_near(double x) { return acos_series(x) * 2.0 / 2.0; }

/* tf2's theta from the clamped cosine x: the series near 1, libm below. */
static inline double slerp_theta(double x) { return x >= ACOS_SERIES_MIN ? slerp_theta_near(x) : acos(x) * 2.0 / 2.0; }
static inline double slerp_inv_sin(double theta) { return theta == 0.0 ? 0.0 : 1.0 / sin_slerp(theta); }

static inline void slerp_constants(const double a[4], const double b[4], double *theta, double *sign,
                                   double *inv_sin, int *same) {
    double x = slerp_cos(a, b, sign);
    *theta = slerp_theta(x);
    *same = (*theta == 0.0);
    *inv_sin = slerp_inv_sin(*theta);
}

/* tf2 TransformAccum::accum for one leg: (vec, quat) = st * (vec, quat). */
static inline void accum_leg(const double st_t[3], const double st_q[4], double vec[3], double quat[4]) {
    double r[3];
    quat_rotate(st_q, vec, r);
    for (int i = 0; i < 3; i++) vec[i] = r[i] + st_t[i];
    quat_mul(st_q, quat, quat);
}

/*
 * One leg into a side's accumulator, which starts as the identity. The first leg of a side
 * is taken as it is: tf2's product with the identity gives the same numbers (it adds and
 * multiplies zeros; at most the sign of a zero component can differ), so the multiply is
 * skipped. Both the scalar and the batch lookup do this, so they still agree bit for bit.
 */
static inline void accum_side(const double st_t[3], const double st_q[4], double vec[3], double quat[4],
                              int legs_before) {
    if (legs_before == 0) {
        for (int i = 0; i < 3; i++) vec[i] = st_t[i];
        for (int i = 0; i < 4; i++) quat[i] = st_q[i];
    } else {
        accum_leg(st_t, st_q, vec, quat);
    }
}

/* How tf2's walk ended: which of TransformAccum::finalize's cases applies. */
enum walk_ending { END_IDENTITY, END_TARGET_PARENT_OF_SOURCE, END_SOURCE_PARENT_OF_TARGET, END_FULL };

/*
 * The ending finalize is computed with, given how many legs each side holds: a side with none
 * is the identity, and composing with it (or with its inverse) changes no number, as above.
 */
static inline int accum_ending(int end, int src_n, int tgt_n) {
    if (end == END_FULL && tgt_n == 0) return src_n == 0 ? END_IDENTITY : END_TARGET_PARENT_OF_SOURCE;
    if (end == END_FULL && src_n == 0) return END_SOURCE_PARENT_OF_TARGET;
    return end;
}

/* tf2 TransformAccum::finalize: the result's translation and rotation, before the matrix. */
static inline void accum_result(int end, const double src_t[3], const double src_q[4], const double tgt_t[3],
                                const double tgt_q[4], double rt[3], double rq[4]) {
    rt[0] = rt[1] = rt[2] = 0.0;
    rq[0] = rq[1] = rq[2] = 0.0;
    rq[3] = 1.0;
    if (end == END_TARGET_PARENT_OF_SOURCE) {
        for (int i = 0; i < 3; i++) rt[i] = src_t[i];
        for (int i = 0; i < 4; i++) rq[i] = src_q[i];
    } else if (end == END_SOURCE_PARENT_OF_TARGET || end == END_FULL) {
        double inv_q[4] = {-tgt_q[0], -tgt_q[1], -tgt_q[2], tgt_q[3]};
        double neg_t[3] = {-tgt_t[0], -tgt_t[1], -tgt_t[2]};
        double inv_t[3];
        quat_rotate(inv_q, neg_t, inv_t);
        if (end == END_SOURCE_PARENT_OF_TARGET) {
            for (int i = 0; i < 3; i++) rt[i] = inv_t[i];
            for (int i = 0; i < 4; i++) rq[i] = inv_q[i];
        } else {
            double r[3];
            quat_rotate(inv_q, src_t, r);
            for (int i = 0; i < 3; i++) rt[i] = r[i] + inv_t[i];
            quat_mul(inv_q, src_q, rq);
        }
    }
}

#endif
