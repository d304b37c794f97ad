// torn_reader: a C++ reader process for the seqlock stress of tests/seqlock_stress.py.
//
// The stress writer stores root -> f1 -> f2 -> f3, each transform a function of its stamp
// alone (seqlock_stress.derive): frame k has translation (a, 2a, 3a), a = 0.5 (k + 1) s, and a
// rotation about z by 0.2 (k + 1) s (s: the stamp in seconds). Both are linear in time, so every
// lookup, exact or interpolated, one hop or three, must equal the derivation within rounding,
// whatever the writer is doing. A mismatch is a torn or mixed read.
//
//   torn_reader SEGMENT SECONDS SEED [SKEW]
// prints one JSON line: {"checked": N, "unavailable": U, "bad": B, "example": "..."}.
// SKEW (default 1) scales the expected values: any other value must make every check fail,
// which proves the checks can fail.
#include <shmtf/buffer.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

namespace {

double skew = 1.0;

struct Expect {
  double t[3];
  double yaw;
};

// hops frames ending at f3 (k = 3 - hops .. 2), composed from the top as tf2 does
Expect chain(double stamp_ns, int hops) {
  Expect e{{0, 0, 0}, 0};
  const double s = stamp_ns / 1e9;
  for (int k = 3 - hops; k < 3; k++) {
    const double a = 0.5 * (k + 1) * s * skew;
    const double tk[3] = {a, 2 * a, 3 * a};
    const double c = std::cos(e.yaw), sn = std::sin(e.yaw);
    e.t[0] += c * tk[0] - sn * tk[1];
    e.t[1] += sn * tk[0] + c * tk[1];
    e.t[2] += tk[2];
    e.yaw += 0.2 * (k + 1) * s;
  }
  return e;
}

double angle_diff(double a, double b) {
  double d = std::fmod(a - b + M_PI, 2 * M_PI);
  if (d < 0) d += 2 * M_PI;
  return std::fabs(d - M_PI);
}

bool matches(const double t[3], const double q[4], double stamp_ns, int hops) {
  const Expect e = chain(stamp_ns, hops);
  double scale = 1.0;
  for (double v : e.t) scale = std::fmax(scale, std::fabs(v));
  for (int i = 0; i < 3; i++)
    if (std::fabs(t[i] - e.t[i]) > 1e-9 * scale) return false;
  const double yaw = 2.0 * std::atan2(q[2], q[3]);
  return angle_diff(yaw, e.yaw) <= 1e-9 && std::fabs(q[0]) <= 1e-9 && std::fabs(q[1]) <= 1e-9;
}

}  // namespace

int main(int argc, char **argv) {
  if (argc < 4) return 2;
  const std::string name = argv[1];
  const double seconds = std::atof(argv[2]);
  std::mt19937_64 rng(std::strtoull(argv[3], nullptr, 10));
  if (argc > 4) skew = std::atof(argv[4]);
  shmtf::Buffer buf(name);
  long checked = 0, unavailable = 0, bad = 0;
  std::string example;
  auto fail = [&](const std::string &what) {
    bad++;
    if (example.empty()) example = what;
  };
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  std::vector<std::int64_t> stamps(16);
  while (std::chrono::steady_clock::now() < end) {
    try {
      // the latest common time, one hop and the chain
      auto latest = buf.lookupTransform("root", "f3", shmtf::TimePointZero);
      const std::int64_t newest = static_cast<std::int64_t>(latest.header.stamp.sec) * 1000000000LL +
                                  latest.header.stamp.nanosec;
      const double lt[3] = {latest.transform.translation.x, latest.transform.translation.y,
                            latest.transform.translation.z};
      const double lq[4] = {latest.transform.rotation.x, latest.transform.rotation.y,
                            latest.transform.rotation.z, latest.transform.rotation.w};
      if (matches(lt, lq, static_cast<double>(newest), 3)) checked++;
      else fail("latest chain at " + std::to_string(newest));
      // somewhere in the last 8 ms: exact stamps and between them
      for (int i = 0; i < 8; i++) {
        const std::int64_t when = newest - static_cast<std::int64_t>(rng() % 8000000);
        const int hops = 1 + static_cast<int>(rng() % 3);
        const char *target = hops == 3 ? "root" : hops == 2 ? "f1" : "f2";
        try {
          auto r = buf.lookupTransform(target, "f3", when);
          const double t[3] = {r.transform.translation.x, r.transform.translation.y,
                               r.transform.translation.z};
          const double q[4] = {r.transform.rotation.x, r.transform.rotation.y, r.transform.rotation.z,
                               r.transform.rotation.w};
          if (matches(t, q, static_cast<double>(when), hops)) checked++;
          else fail(std::string(target) + "<-f3 at " + std::to_string(when));
        } catch (const shmtf::ExtrapolationException &) {
          unavailable++;  // that stamp left the ring
        }
      }
      // a batch
      for (size_t i = 0; i < stamps.size(); i++)
        stamps[i] = newest - 6000000 + static_cast<std::int64_t>(i) * 375000;
      try {
        auto rows = buf.lookupMany("root", "f3", stamps);
        for (size_t i = 0; i < rows.size(); i++) {
          if (matches(rows[i].translation.data(), rows[i].rotation.data(),
                      static_cast<double>(stamps[i]), 3))
            checked++;
          else fail("lookupMany row at " + std::to_string(stamps[i]));
        }
      } catch (const shmtf::ExtrapolationException &) {
        unavailable++;
      }
    } catch (const shmtf::TransformException &e) {
      // frames not written yet, or a stamp gone: only a torn value is an error
      if (e.status() == SHMTF_E_CONTENDED || e.status() == SHMTF_E_CORRUPT) fail(e.what());
      else unavailable++;
    }
  }
  std::string esc;
  for (char c : example) esc += c == '"' ? '\'' : c;
  std::printf("{\"checked\": %ld, \"unavailable\": %ld, \"bad\": %ld, \"example\": \"%s\"}\n",
              checked, unavailable, bad, esc.c_str());
  return 0;
}
