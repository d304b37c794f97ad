// cpp_bench: C++ lookups timed on one side, shmtf::Buffer (-DBENCH_SHMTF) or tf2::BufferCore
// (-DBENCH_TF2); bench/cpp.py builds both, feeds them the same chain and runs them in turns.
//
//   cpp_bench SAMPLES_FILE SEGMENT DEPTH LATEST_NS MID_NS SWEEP_FIRST_NS SWEEP_STEP_NS N_STAMPS CALLS [ONLY]
// ONLY (latest, interpolated or many): run just that loop, CALLS times (rounds for many), with no
// warm-up; bench/cpp.py counts its instructions under callgrind, minus a run with CALLS = 0.
// SAMPLES_FILE: records of (int32 edge, int64 stamp, 7 doubles t xyz q xyzw), the chain's samples
// (tf2 loads them into its BufferCore; shmtf reads the segment the harness wrote them into).
// Prints one JSON line: ns per call for "latest", "interpolated", ns per stamp for "many",
// and each scenario's answer (translation and rotation) so the harness can compare the sides.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#ifdef BENCH_SHMTF
#include <shmtf/buffer.hpp>
#endif
#ifdef BENCH_TF2
#include <geometry_msgs/msg/transform_stamped.hpp>
#include <tf2/buffer_core.h>
#endif

static const char *FRAMES[] = {"map", "odom", "base_link", "torso", "shoulder", "wrist", "camera"};

static std::string only;

template <class F>
double time_ns_per_call(F &&f, long calls) {
  if (!only.empty()) {
    for (long i = 0; i < calls; i++) f(i);
    return 0;
  }
  for (long i = 0; i < calls / 10; i++) f(i);  // warm-up
  auto t0 = std::chrono::steady_clock::now();
  for (long i = 0; i < calls; i++) f(i);
  auto t1 = std::chrono::steady_clock::now();
  return std::chrono::duration<double, std::nano>(t1 - t0).count() / static_cast<double>(calls);
}

static volatile double sink;

struct Answer {
  double v[7];
};

int main(int argc, char **argv) {
  if (argc < 10) return 2;
  const std::string samples = argv[1], segment = argv[2];
  const int depth = std::atoi(argv[3]);
  const long long latest = std::atoll(argv[4]), mid = std::atoll(argv[5]);
  const long long first = std::atoll(argv[6]), step = std::atoll(argv[7]);
  const long n = std::atol(argv[8]), calls = std::atol(argv[9]);
  if (argc > 10) only = argv[10];
  auto run = [&](const char *scenario) { return only.empty() || only == scenario; };
  const std::string target = FRAMES[0], source = FRAMES[depth];
  std::vector<std::int64_t> stamps(n);
  for (long i = 0; i < n; i++) stamps[i] = first + i * step;
  std::vector<double> tr(3 * n), rot(4 * n);
  Answer a_latest{}, a_mid{}, a_many{};
  double ns_latest = 0, ns_mid = 0, ns_many = 0;
  long long stamp_latest = 0;
  (void)samples;
  (void)latest;
#ifdef BENCH_SHMTF
  shmtf::Buffer buf(segment);
  auto put = [](Answer &a, const shmtf::TransformStamped &t) {
    a = {{t.transform.translation.x, t.transform.translation.y, t.transform.translation.z,
          t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
          t.transform.rotation.w}};
  };
  auto l = buf.lookupTransform(target, source, shmtf::TimePointZero);
  put(a_latest, l);
  stamp_latest = static_cast<long long>(l.header.stamp.sec) * 1000000000LL + l.header.stamp.nanosec;
  put(a_mid, buf.lookupTransform(target, source, shmtf::Time(mid)));
  if (run("latest")) ns_latest = time_ns_per_call([&](long) {
    sink = buf.lookupTransform(target, source, shmtf::TimePointZero).transform.translation.x;
  }, calls);
  const shmtf::TimePoint when{std::chrono::nanoseconds(mid)};
  if (run("interpolated")) ns_mid = time_ns_per_call([&](long) {
    sink = buf.lookupTransform(target, source, when).transform.translation.x;
  }, calls);
  const long rounds = !only.empty() ? calls : calls / n > 3 ? calls / n : 3;
  if (run("many")) ns_many = time_ns_per_call([&](long) {
    buf.lookupMany(target, source, stamps.data(), n, tr.data(), rot.data());
    sink = tr[0];
  }, rounds) / static_cast<double>(n);
#endif
#ifdef BENCH_TF2
  tf2::BufferCore core(tf2::Duration(std::chrono::seconds(10)));
  {
    std::ifstream in(samples, std::ios::binary);
    for (;;) {
      std::int32_t edge;
      std::int64_t stamp;
      double v[7];
      if (!in.read(reinterpret_cast<char *>(&edge), sizeof edge)) break;
      in.read(reinterpret_cast<char *>(&stamp), sizeof stamp);
      in.read(reinterpret_cast<char *>(v), sizeof v);
      geometry_msgs::msg::TransformStamped m;
      m.header.frame_id = FRAMES[edge - 1];
      m.child_frame_id = FRAMES[edge];
      m.header.stamp.sec = static_cast<std::int32_t>(stamp / 1000000000LL);
      m.header.stamp.nanosec = static_cast<std::uint32_t>(stamp % 1000000000LL);
      m.transform.translation.x = v[0];
      m.transform.translation.y = v[1];
      m.transform.translation.z = v[2];
      m.transform.rotation.x = v[3];
      m.transform.rotation.y = v[4];
      m.transform.rotation.z = v[5];
      m.transform.rotation.w = v[6];
      core.setTransform(m, "bench", false);
    }
  }
  auto put = [](Answer &a, const geometry_msgs::msg::TransformStamped &t) {
    a = {{t.transform.translation.x, t.transform.translation.y, t.transform.translation.z,
          t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
          t.transform.rotation.w}};
  };
  const tf2::TimePoint zero = tf2::TimePointZero;
  const tf2::TimePoint when{std::chrono::nanoseconds(mid)};
  auto l = core.lookupTransform(target, source, zero);
  put(a_latest, l);
  stamp_latest = static_cast<long long>(l.header.stamp.sec) * 1000000000LL + l.header.stamp.nanosec;
  put(a_mid, core.lookupTransform(target, source, when));
  if (run("latest")) ns_latest = time_ns_per_call([&](long) {
    sink = core.lookupTransform(target, source, zero).transform.translation.x;
  }, calls);
  if (run("interpolated")) ns_mid = time_ns_per_call([&](long) {
    sink = core.lookupTransform(target, source, when).transform.translation.x;
  }, calls);
  // tf2 has no batch: one lookupTransform per stamp into the same arrays
  const long rounds = !only.empty() ? calls : calls / n > 3 ? calls / n / 4 + 1 : 2;
  if (run("many")) ns_many = time_ns_per_call([&](long) {
    for (long i = 0; i < n; i++) {
      auto t = core.lookupTransform(target, source, tf2::TimePoint(std::chrono::nanoseconds(stamps[i])));
      tr[3 * i] = t.transform.translation.x;
      tr[3 * i + 1] = t.transform.translation.y;
      tr[3 * i + 2] = t.transform.translation.z;
      rot[4 * i] = t.transform.rotation.x;
      rot[4 * i + 1] = t.transform.rotation.y;
      rot[4 * i + 2] = t.transform.rotation.z;
      rot[4 * i + 3] = t.transform.rotation.w;
    }
    sink = tr[0];
  }, rounds) / static_cast<double>(n);
#endif
  const long last = n - 1;
  a_many = {{tr[3 * last], tr[3 * last + 1], tr[3 * last + 2], rot[4 * last], rot[4 * last + 1],
             rot[4 * last + 2], rot[4 * last + 3]}};
  auto arr = [](const Answer &a) {
    std::string s = "[";
    char b[40];
    for (int i = 0; i < 7; i++) {
      std::snprintf(b, sizeof b, "%s%.17g", i ? ", " : "", a.v[i]);
      s += b;
    }
    return s + "]";
  };
  std::printf("{\"latest\": %.4f, \"interpolated\": %.4f, \"many\": %.5f, \"stamp_latest\": %lld, "
              "\"answer_latest\": %s, \"answer_mid\": %s, \"answer_many_last\": %s}\n",
              ns_latest, ns_mid, ns_many, stamp_latest, arr(a_latest).c_str(), arr(a_mid).c_str(),
              arr(a_many).c_str());
  return 0;
}
