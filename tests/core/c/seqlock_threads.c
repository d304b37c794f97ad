/*
 * seqlock_threads: one writer thread and reader threads on one segment, in one process, every
 * answer checked against the transform derived from its stamp.
 *
 * The cross-process stresses (tests/support/seqlock_stress.py, tests/capi/c/torn_reader.cpp)
 * need Python for the writer; this one is C alone, so that it runs where only the C core is
 * built: cross-compiled for aarch64 and run under qemu-user by tests/core/test_core_aarch64.py.
 *
 * The writer thread stores root -> f1 -> f2 -> f3 with the core's own insert (store_set), each
 * transform a function of its stamp alone: frame k has translation (a, 2a, 3a), a = 0.5 (k + 1) s,
 * and a rotation about z by 0.2 (k + 1) s (s: the stamp in seconds). Stamps step by 1 ms and go
 * in in blocks of 8 in a shuffled order, so a late one lands in the middle of the ring and shifts
 * the newer samples; the ring holds 16 samples, so it wraps all the time. Readers look up through
 * the public C API (shmtf.h): the latest common time, stamps in the last 8 ms (exact and between
 * samples; both are linear in time, so every bracket interpolates to the derivation) over one to
 * three hops, and batches. A stamp that left the ring is counted as unavailable; any answer that
 * differs from the derivation is a torn or mixed read.
 *
 *   seqlock_threads NAME SECONDS READERS [SKEW]
 *
 * prints one JSON line {"writes": W, "checked": N, "unavailable": U, "bad": B, "example": "..."}.
 * SKEW (default 1) scales the expected values: any other value must make every check fail, which
 * proves the checks can fail.
 */
#define _GNU_SOURCE
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <shmtf.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

#include "store.h"

#define RING 16
#define STEP_NS 1000000LL
#define START_NS 1000000000LL
#define BATCH 16

static const char *const FRAMES[4] = {"root", "f1", "f2", "f3"};
static const int ORDER[8] = {0, 3, 7, 1, 5, 2, 6, 4};
static double skew = 1.0;
static const char *segment;
static atomic_int stop;
static atomic_long writes;

typedef struct {
    unsigned long long rng;
    long checked, unavailable, bad;
    char example[160];
} reader_t;

static uint64_t mono_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* frame k (0: f1 under root) at stamp_ns: translation t, rotation q (x, y, z, w) */
static void derive(int k, double stamp_ns, double t[3], double q[4]) {
    const double s = stamp_ns / 1e9, a = 0.5 * (k + 1) * s, angle = 0.2 * (k + 1) * s;
    t[0] = a, t[1] = 2 * a, t[2] = 3 * a;
    q[0] = 0, q[1] = 0, q[2] = sin(angle / 2), q[3] = cos(angle / 2);
}

static void *writer_main(void *arg) {
    store_t *st = arg;
    for (long block = 0; !atomic_load(&stop); block++) {
        for (int i = 0; i < 8; i++) {
            const int64_t stamp = START_NS + (block * 8 + ORDER[i]) * STEP_NS;
            for (int k = 0; k < 3; k++) {
                tf_in_t in = {FRAMES[k], strlen(FRAMES[k]), FRAMES[k + 1], strlen(FRAMES[k + 1]), stamp};
                derive(k, (double)stamp, in.t, in.q);
                store_set(st, &in, 0, "stress", 6, mono_ns(), NULL);
            }
        }
        atomic_fetch_add(&writes, 24);
    }
    return NULL;
}

static double angle_diff(double a, double b) {
    double d = fmod(a - b + M_PI, 2 * M_PI);
    if (d < 0) d += 2 * M_PI;
    return fabs(d - M_PI);
}

/* whether (t, q) is the chain of `hops` frames ending at f3, composed from the top, at stamp_ns */
static int matches(const double t[3], const double q[4], double stamp_ns, int hops) {
    double et[3] = {0, 0, 0}, yaw = 0;
    const double s = stamp_ns / 1e9;
    for (int k = 3 - hops; k < 3; k++) {
        const double a = 0.5 * (k + 1) * s * skew, tk[3] = {a, 2 * a, 3 * a};
        const double c = cos(yaw), sn = sin(yaw);
        et[0] += c * tk[0] - sn * tk[1];
        et[1] += sn * tk[0] + c * tk[1];
        et[2] += tk[2];
        yaw += 0.2 * (k + 1) * s;
    }
    double scale = 1.0;
    for (int i = 0; i < 3; i++) scale = fmax(scale, fabs(et[i]));
    for (int i = 0; i < 3; i++)
        if (fabs(t[i] - et[i]) > 1e-9 * scale) return 0;
    const double got = 2.0 * atan2(q[2], q[3]);
    return angle_diff(got, yaw) <= 1e-9 * fmax(1.0, fabs(yaw)) && fabs(q[0]) <= 1e-9 && fabs(q[1]) <= 1e-9;
}

static unsigned long long next(reader_t *r) { /* xorshift64 */
    r->rng ^= r->rng << 13, r->rng ^= r->rng >> 7, r->rng ^= r->rng << 17;
    return r->rng;
}

static void fail(reader_t *r, const char *what, int64_t stamp) {
    r->bad++;
    if (!r->example[0]) snprintf(r->example, sizeof r->example, "%s at %lld", what, (long long)stamp);
}

/* a lookup's error: a stamp that left the ring (or frames not there yet) is no torn read */
static void refused(reader_t *r, int rc, int64_t stamp) {
    if (rc == SHMTF_E_CONTENDED || rc == SHMTF_E_CORRUPT || rc >= SHMTF_E_USAGE) fail(r, shmtf_last_error(), stamp);
    else r->unavailable++;
}

static void *reader_main(void *arg) {
    reader_t *r = arg;
    shmtf_reader *rd = NULL;
    if (shmtf_attach(segment, &rd) != SHMTF_OK) {
        fail(r, shmtf_last_error(), 0);
        return NULL;
    }
    int64_t stamps[BATCH];
    double tr[3 * BATCH], rot[4 * BATCH];
    while (!atomic_load(&stop)) {
        shmtf_transform tf;
        int rc = shmtf_lookup_transform(rd, "root", "f3", 0, &tf);
        if (rc) {
            refused(r, rc, 0);
            continue;
        }
        const int64_t newest = tf.stamp_ns;
        if (matches(tf.translation, tf.rotation, (double)newest, 3)) r->checked++;
        else fail(r, "latest root<-f3", newest);
        for (int i = 0; i < 8; i++) {
            const int64_t when = newest - (int64_t)(next(r) % 8000000);
            const int hops = 1 + (int)(next(r) % 3);
            rc = shmtf_lookup_transform(rd, FRAMES[3 - hops], "f3", when, &tf);
            if (rc) refused(r, rc, when);
            else if (matches(tf.translation, tf.rotation, (double)when, hops)) r->checked++;
            else fail(r, FRAMES[3 - hops], when);
        }
        for (int i = 0; i < BATCH; i++) stamps[i] = newest - 6000000 + i * 375000;
        rc = shmtf_lookup_many(rd, "root", "f3", stamps, BATCH, tr, rot);
        if (rc) {
            refused(r, rc, stamps[0]);
            continue;
        }
        for (int i = 0; i < BATCH; i++) {
            if (matches(tr + 3 * i, rot + 4 * i, (double)stamps[i], 3)) r->checked++;
            else fail(r, "lookup_many root<-f3", stamps[i]);
        }
    }
    shmtf_detach(rd);
    return NULL;
}

int main(int argc, char **argv) {
    if (argc < 4) {
        fprintf(stderr, "usage: seqlock_threads NAME SECONDS READERS [SKEW]\n");
        return 2;
    }
    segment = argv[1];
    const double seconds = atof(argv[2]);
    const int readers = atoi(argv[3]);
    if (argc > 4) skew = atof(argv[4]);
    if (readers < 1 || readers > 16) return 2;

    const uint64_t size = shmtf_segment_size(8, 32, RING);
    int fd = shm_open(segment, O_CREAT | O_EXCL | O_RDWR, 0644);
    if (fd < 0 || ftruncate(fd, (off_t)size) != 0) {
        perror("shm_open");
        return 1;
    }
    uint8_t *base = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    close(fd);
    if (base == MAP_FAILED) {
        perror("mmap");
        shm_unlink(segment);
        return 1;
    }
    store_t st;
    const char *why = store_format(base, size, 8, RING, 32, 10000000000LL, 1, (uint32_t)getpid(), 0);
    if (!why) why = store_open(&st, base, size);
    if (why) {
        fprintf(stderr, "%s\n", why);
        shm_unlink(segment);
        return 1;
    }
    pthread_t writer, threads[16];
    reader_t state[16];
    memset(state, 0, sizeof state);
    pthread_create(&writer, NULL, writer_main, &st);
    while (atomic_load(&writes) == 0) usleep(1000); /* a whole block first: every frame exists */
    for (int i = 0; i < readers; i++) {
        state[i].rng = 0x9E3779B97F4A7C15ull * (unsigned long long)(i + 1);
        pthread_create(&threads[i], NULL, reader_main, &state[i]);
    }
    struct timespec run = {(time_t)seconds, (long)((seconds - (double)(time_t)seconds) * 1e9)};
    while (nanosleep(&run, &run) != 0) continue; /* (interrupted: sleep the rest) */
    atomic_store(&stop, 1);
    pthread_join(writer, NULL);
    long checked = 0, unavailable = 0, bad = 0;
    const char *example = "";
    for (int i = 0; i < readers; i++) {
        pthread_join(threads[i], NULL);
        checked += state[i].checked, unavailable += state[i].unavailable, bad += state[i].bad;
        if (!*example && state[i].example[0]) example = state[i].example;
    }
    store_release(&st);
    munmap(base, size);
    shm_unlink(segment);
    printf("{\"writes\": %ld, \"checked\": %ld, \"unavailable\": %ld, \"bad\": %ld, \"example\": \"",
           atomic_load(&writes), checked, unavailable, bad);
    for (const char *c = example; *c; c++) putchar(*c == '"' || *c == '\\' ? '\'' : *c);
    puts("\"}");
    return 0;
}
