/*
 * The range of stamps and durations shmtf stores and looks up, and overflow-free comparisons
 * over it (issue 12).
 *
 * A ROS stamp is a builtin_interfaces/Time: int32 seconds and nanoseconds in [0, 10^9). The
 * stamps it can carry, as int64 nanoseconds, are [SHMTF_STAMP_MIN, SHMTF_STAMP_MAX], about
 * +-2.1e18, a quarter of int64's range each way. A cache time is a builtin_interfaces/Duration,
 * the same range, and must be positive. So for any two stamps a, b and a cache time c that
 * passed these checks, a - b, a + c and a - c lie within +-4.3e18 and cannot overflow int64
 * (+-9.2e18). Stamps read back from shared memory are not trusted to be in range (a damaged or
 * hostile segment): the comparisons below are exact for every int64 value.
 */
#ifndef SHMTF_TIMERANGE_H
#define SHMTF_TIMERANGE_H

#include <stdint.h>

#define SHMTF_STAMP_MIN (-2147483648LL * 1000000000LL)
#define SHMTF_STAMP_MAX (2147483647LL * 1000000000LL + 999999999LL)
#define SHMTF_CACHE_TIME_MAX SHMTF_STAMP_MAX /* the longest builtin_interfaces/Duration */

/* Why a stamp outside the range is refused, in every binding's message. */
#define STAMP_RANGE_TEXT                                                                                         \
    "a builtin_interfaces/Time cannot carry it (its seconds must fit in int32: "                                 \
    "-2147483648000000000 to 2147483647999999999 ns)"

/* Whether a builtin_interfaces/Time can carry `ns`. */
static inline int stamp_in_range(int64_t ns) { return ns >= SHMTF_STAMP_MIN && ns <= SHMTF_STAMP_MAX; }

/*
 * Exactly whether a + window < b, for every int64 a and b and every window >= 0 (tf2's
 * "older than the cache window" tests). When b > a, b - a is in [1, 2^64 - 1], which the
 * unsigned subtraction gives exactly (wrapping is defined for unsigned types).
 */
static inline int older_than_window(int64_t a, int64_t window, int64_t b) {
    return b > a && (uint64_t)b - (uint64_t)a > (uint64_t)window;
}

#endif
