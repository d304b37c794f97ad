/* The machine's floor for one process waking another: bare FUTEX_WAKE -> FUTEX_WAIT between two
 * C processes, no shmtf, no Python. bench/notify.py builds and runs it beside shmtf's waits.
 *
 *   futex_floor N     fork a reader; the parent stores N stamps 1 to 3 ms apart (CLOCK_MONOTONIC
 *                     in a shared page, then a release increment of the futex word and a
 *                     FUTEX_WAKE); the reader FUTEX_WAITs on the word and prints, one per line,
 *                     the nanoseconds from the stamp to its wake-up.
 */
#define _GNU_SOURCE
#include <linux/futex.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

struct page {
    _Atomic uint32_t word;
    _Atomic uint32_t reader_ready;
    _Atomic uint64_t stamp;
    _Atomic uint32_t done;
};

static uint64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static long futex(_Atomic uint32_t *word, int op, uint32_t val, const struct timespec *timeout) {
    return syscall(SYS_futex, (uint32_t *)word, op, val, timeout, NULL, 0);
}

static void reader(struct page *p, long n) {
    uint64_t *lat = calloc((size_t)n, sizeof *lat);
    long got = 0;
    uint32_t last = atomic_load_explicit(&p->word, memory_order_acquire);
    struct timespec timeout = {1, 0};
    atomic_store(&p->reader_ready, 1);
    while (got < n) {
        futex(&p->word, FUTEX_WAIT, last, &timeout);
        uint32_t word = atomic_load_explicit(&p->word, memory_order_acquire);
        if (word == last) {
            if (atomic_load(&p->done)) break;
            continue;
        }
        uint64_t woke = now_ns();
        last = word;
        lat[got++] = woke - atomic_load_explicit(&p->stamp, memory_order_relaxed);
    }
    for (long i = 0; i < got; i++) printf("%llu\n", (unsigned long long)lat[i]);
    fflush(stdout);
    free(lat);
}

int main(int argc, char **argv) {
    long n = argc > 1 ? atol(argv[1]) : 2000;
    struct page *p = mmap(NULL, 4096, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) return 1;
    pid_t child = fork();
    if (child < 0) return 1;
    if (child == 0) {
        reader(p, n - 50);
        _exit(0);
    }
    while (!atomic_load(&p->reader_ready)) usleep(1000);
    usleep(100000);
    srand(1);
    for (long i = 0; i < n; i++) {
        struct timespec gap = {0, 1000000 + rand() % 2000000};
        nanosleep(&gap, NULL);
        atomic_store_explicit(&p->stamp, now_ns(), memory_order_relaxed);
        atomic_fetch_add_explicit(&p->word, 1, memory_order_release);
        futex(&p->word, FUTEX_WAKE, INT32_MAX, NULL);
    }
    atomic_store(&p->done, 1);
    futex(&p->word, FUTEX_WAKE, INT32_MAX, NULL);
    int status = 0;
    waitpid(child, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : 1;
}
