// wait: one waiting canTransform through shmtf::Buffer, for tests/capi/test_cpp_wait.py.
//
//   wait SEGMENT TARGET SOURCE TIMEOUT_MS
//
// Attaches, prints "ready", waits up to TIMEOUT_MS for TARGET <- SOURCE (latest), then prints
// "OK END_MONO_NS WALL_NS SWITCHES": OK 1 when the transform came, the CLOCK_MONOTONIC time the
// wait returned, how long it took, and the voluntary context switches meanwhile (how often the
// thread went to sleep: a 1 ms poll makes one per millisecond, the notify word one per wake).
#include <sys/resource.h>
#include <time.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>

#include <shmtf/buffer.hpp>

static long long mono_ns() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

int main(int argc, char **argv) {
  if (argc != 5) return 2;
  shmtf::Buffer buffer(argv[1]);
  if (!buffer.isAttached()) {
    std::printf("not attached\n");
    return 3;
  }
  std::printf("ready\n");
  std::fflush(stdout);
  rusage before, after;
  getrusage(RUSAGE_SELF, &before);
  const long long t0 = mono_ns();
  const bool ok = buffer.canTransform(argv[2], argv[3], shmtf::TimePointZero,
                                      std::chrono::milliseconds(std::atoi(argv[4])));
  const long long t1 = mono_ns();
  getrusage(RUSAGE_SELF, &after);
  std::printf("%d %lld %lld %ld\n", ok ? 1 : 0, t1, t1 - t0, after.ru_nvcsw - before.ru_nvcsw);
  return 0;
}
