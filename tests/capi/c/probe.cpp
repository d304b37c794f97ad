// probe.cpp: the probe protocol of probe.c answered through shmtf::Buffer (shmtf/buffer.hpp),
// so tests hold the C++ layer (times, messages, exceptions) to Python's answers too.
// Commands: attach, lookup, full, can, many, yaml, string (see probe.c).
#include <shmtf/buffer.hpp>

#include <cstdio>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

namespace {

std::string escaped(const std::string &s) {
  std::string o;
  for (char c : s) {
    if (c == '\\') o += "\\\\";
    else if (c == '\n') o += "\\n";
    else if (c == '\t') o += "\\t";
    else o += c;
  }
  return o;
}

const char *exception_name(const shmtf::TransformException &e) {
  if (dynamic_cast<const shmtf::LookupException *>(&e)) return "LookupException";
  if (dynamic_cast<const shmtf::ConnectivityException *>(&e)) return "ConnectivityException";
  if (dynamic_cast<const shmtf::ExtrapolationException *>(&e)) return "ExtrapolationException";
  if (dynamic_cast<const shmtf::InvalidArgumentException *>(&e)) return "InvalidArgumentException";
  if (dynamic_cast<const shmtf::TimeoutException *>(&e)) return "TimeoutException";
  return "-";
}

void put_tf(const shmtf::TransformStamped &t) {
  const long long ns = static_cast<long long>(t.header.stamp.sec) * 1000000000LL + t.header.stamp.nanosec;
  std::printf("ok\t%lld\t%a\t%a\t%a\t%a\t%a\t%a\t%a\n", ns, t.transform.translation.x,
              t.transform.translation.y, t.transform.translation.z, t.transform.rotation.x,
              t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w);
}

std::vector<std::string> split(const std::string &line) {
  std::vector<std::string> f;
  std::string cur;
  for (char c : line) {
    if (c == '\t') {
      f.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  f.push_back(cur);
  return f;
}

}  // namespace

int main() {
  std::unique_ptr<shmtf::Buffer> buf;
  std::string line;
  while (std::getline(std::cin, line)) {
    auto f = split(line);
    f.resize(f.size() + 8);
    const std::string &cmd = f[0];
    try {
      if (cmd == "attach") {
        buf = std::make_unique<shmtf::Buffer>(f[1]);
        std::puts(buf->isAttached() ? "ok" : "err\tE_NOT_FOUND\t-\tnot attached");
      } else if (cmd == "lookup") {
        // times as std::chrono time points (tf2::TimePoint), as a node passes them
        shmtf::TimePoint when{std::chrono::nanoseconds(std::stoll(f[3]))};
        put_tf(buf->lookupTransform(f[1], f[2], when));
      } else if (cmd == "full") {
        put_tf(buf->lookupTransform(f[1], std::stoll(f[2]), f[3], std::stoll(f[4]), f[5]));
      } else if (cmd == "can") {
        std::string why;
        if (buf->canTransform(f[1], f[2], std::stoll(f[3]), &why)) std::puts("ok");
        else std::printf("err\t-\t-\t%s\n", escaped(why).c_str());
      } else if (cmd == "many") {
        size_t k = std::stoull(f[3]);
        f.resize(4 + k + 8);
        std::vector<std::int64_t> st(k);
        for (size_t i = 0; i < k; i++) st[i] = std::stoll(f[4 + i]);
        auto out = buf->lookupMany(f[1], f[2], st);
        std::puts("ok");
        for (const auto &t : out)
          std::printf("%a\t%a\t%a\t%a\t%a\t%a\t%a\n", t.translation[0], t.translation[1],
                      t.translation[2], t.rotation[0], t.rotation[1], t.rotation[2], t.rotation[3]);
      } else if (cmd == "yaml" || cmd == "string") {
        std::string t = cmd == "yaml" ? buf->allFramesAsYAML() : buf->allFramesAsString();
        std::printf("ok\t%zu\n%s\n", t.size(), t.c_str());
      } else {
        std::puts("err\tE_USAGE\t-\tunknown command");
      }
    } catch (const shmtf::TransformException &e) {
      std::printf("err\t%s\t%s\t%s\n", shmtf_status_name(e.status()), exception_name(e),
                  escaped(e.what()).c_str());
    }
    std::fflush(stdout);
  }
  return 0;
}
