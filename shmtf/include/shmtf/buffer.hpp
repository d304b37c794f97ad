// shmtf/buffer.hpp: shmtf::Buffer, the read side of tf2_ros::Buffer over the shmtf segment (C++17).
//
// A node that used tf2_ros::Buffer + tf2_ros::TransformListener keeps its calls and drops the
// listener: lookups are answered in the calling thread from the host's shared segment (written
// by shmtf-writer), by the same C core as Python's shmtf.Buffer, so answers, exceptions and
// messages are tf2's, bit for bit the same in every language. No rclcpp needed; with rclcpp (or
// builtin_interfaces, geometry_msgs, sensor_msgs) on the include path, their types are accepted
// and returned. docs/cpp.md shows how to switch a node over.
#ifndef SHMTF_BUFFER_HPP
#define SHMTF_BUFFER_HPP

#include <shmtf.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

#if __has_include(<geometry_msgs/msg/transform_stamped.hpp>) && !defined(SHMTF_NO_ROS_MESSAGES)
#include <geometry_msgs/msg/transform_stamped.hpp>
#define SHMTF_HAVE_GEOMETRY_MSGS 1
#endif
#if __has_include(<builtin_interfaces/msg/time.hpp>) && !defined(SHMTF_NO_ROS_MESSAGES)
#include <builtin_interfaces/msg/time.hpp>
#define SHMTF_HAVE_BUILTIN_INTERFACES 1
#endif
#if __has_include(<sensor_msgs/msg/point_cloud2.hpp>) && !defined(SHMTF_NO_ROS_MESSAGES)
#include <sensor_msgs/msg/point_cloud2.hpp>
#define SHMTF_HAVE_SENSOR_MSGS 1
#endif
#if __has_include(<rclcpp/time.hpp>) && !defined(SHMTF_NO_RCLCPP)
#include <rclcpp/duration.hpp>
#include <rclcpp/time.hpp>
#define SHMTF_HAVE_RCLCPP 1
#endif

namespace shmtf {

// ---------------------------------------------------------------- times

/// tf2::TimePoint and tf2::Duration are these very types.
using TimePoint = std::chrono::time_point<std::chrono::system_clock, std::chrono::nanoseconds>;
using Duration = std::chrono::nanoseconds;
inline constexpr TimePoint TimePointZero{};

/// A time as tf2_ros accepts it: a std::chrono system_clock time point (tf2::TimePoint),
/// builtin_interfaces::msg::Time, rclcpp::Time, or int64 nanoseconds. 0 means "latest".
class Time {
 public:
  /// Integer nanoseconds (any integer type; a float is refused at compile time: shmtf does not
  /// guess whether it means seconds or nanoseconds).
  template <class I, std::enable_if_t<std::is_integral_v<I> && !std::is_same_v<I, bool>, int> = 0>
  constexpr Time(I ns) noexcept : ns_(static_cast<std::int64_t>(ns)) {}  // NOLINT
  template <class Dur>
  constexpr Time(const std::chrono::time_point<std::chrono::system_clock, Dur> &t) noexcept  // NOLINT
      : ns_(std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count()) {}
#ifdef SHMTF_HAVE_BUILTIN_INTERFACES
  Time(const builtin_interfaces::msg::Time &t) noexcept  // NOLINT(runtime/explicit)
      : ns_(static_cast<std::int64_t>(t.sec) * 1000000000LL + t.nanosec) {}
#endif
#ifdef SHMTF_HAVE_RCLCPP
  Time(const rclcpp::Time &t) noexcept : ns_(t.nanoseconds()) {}  // NOLINT(runtime/explicit)
#endif
  constexpr std::int64_t nanoseconds() const noexcept { return ns_; }

 private:
  std::int64_t ns_;
};

/// A timeout: any std::chrono duration (or rclcpp::Duration). Zero: do not wait.
class Timeout {
 public:
  constexpr Timeout() noexcept : ns_(0) {}
  template <class Rep, class Period>
  constexpr Timeout(const std::chrono::duration<Rep, Period> &d) noexcept  // NOLINT
      : ns_(std::chrono::duration_cast<std::chrono::nanoseconds>(d)) {}
#ifdef SHMTF_HAVE_RCLCPP
  Timeout(const rclcpp::Duration &d) noexcept : ns_(d.nanoseconds()) {}  // NOLINT
#endif
  constexpr std::chrono::nanoseconds duration() const noexcept { return ns_; }

 private:
  std::chrono::nanoseconds ns_;
};

// ---------------------------------------------------------------- results

#ifdef SHMTF_HAVE_GEOMETRY_MSGS
using TransformStamped = geometry_msgs::msg::TransformStamped;
#else
/// The fields of geometry_msgs::msg::TransformStamped, under the same names, for builds
/// without the ROS message headers.
struct TransformStamped {
  struct {
    struct {
      std::int32_t sec = 0;
      std::uint32_t nanosec = 0;
    } stamp;
    std::string frame_id;
  } header;
  std::string child_frame_id;
  struct {
    struct {
      double x = 0, y = 0, z = 0;
    } translation;
    struct {
      double x = 0, y = 0, z = 0, w = 1;
    } rotation;
  } transform;
};
#endif

/// One stamp of a batch: translation x, y, z and rotation x, y, z, w.
struct Transform {
  std::array<double, 3> translation{};
  std::array<double, 4> rotation{0, 0, 0, 1};
};

// ---------------------------------------------------------------- exceptions (tf2's names)

class TransformException : public std::runtime_error {
 public:
  explicit TransformException(const std::string &what, int status = SHMTF_E_LOOKUP)
      : std::runtime_error(what), status_(status) {}
  /// The shmtf_status code behind the exception.
  int status() const noexcept { return status_; }

 private:
  int status_;
};
class LookupException : public TransformException {
 public:
  explicit LookupException(const std::string &w, int status = SHMTF_E_LOOKUP)
      : TransformException(w, status) {}
};
class ConnectivityException : public TransformException {
 public:
  explicit ConnectivityException(const std::string &w)
      : TransformException(w, SHMTF_E_CONNECTIVITY) {}
};
class ExtrapolationException : public TransformException {
 public:
  explicit ExtrapolationException(const std::string &w)
      : TransformException(w, SHMTF_E_EXTRAPOLATION) {}
};
class InvalidArgumentException : public TransformException {
 public:
  explicit InvalidArgumentException(const std::string &w)
      : TransformException(w, SHMTF_E_INVALID_ARGUMENT) {}
};
class TimeoutException : public TransformException {
 public:
  explicit TimeoutException(const std::string &w) : TransformException(w, SHMTF_E_TIMEOUT) {}
};
/// The segment could not be read (another format version, corrupt...): not one of tf2's errors,
/// but a TransformException, so that code catching tf2's base keeps running. (Before the writer
/// has created the segment, lookups throw LookupException, as tf2 does for unseen frames.)
class SegmentException : public TransformException {
 public:
  SegmentException(const std::string &w, int status) : TransformException(w, status) {}
};

/// Throw the exception for a failed shmtf call with the thread's last error message.
[[noreturn]] inline void throw_status(int status) {
  const std::string m = shmtf_last_error();
  switch (status) {
    case SHMTF_E_LOOKUP: throw LookupException(m);
    case SHMTF_E_CONNECTIVITY: throw ConnectivityException(m);
    case SHMTF_E_EXTRAPOLATION: throw ExtrapolationException(m);
    case SHMTF_E_INVALID_ARGUMENT: throw InvalidArgumentException(m);
    case SHMTF_E_TIMEOUT: throw TimeoutException(m);
    // no segment yet: as tf2 answers a frame it has not seen, with the reason (status() keeps it)
    case SHMTF_E_NOT_FOUND:
    case SHMTF_E_STARTING: throw LookupException(m, status);
    default: throw SegmentException(m, status);
  }
}

// ---------------------------------------------------------------- the buffer

/// The read side of tf2_ros::Buffer, answered from the host's shmtf segment.
///
/// Thread-safe: calls from several threads are serialised by a mutex (an uncontended lock
/// costs a few nanoseconds). Construction never fails because the writer is not up yet: the
/// Buffer attaches on its first call after the writer created the segment, and re-attaches
/// by itself when the writer restarts.
class Buffer {
 public:
  /// Attach to `segment` (empty: $SHMTF_SEGMENT, else /shmtf_domain_<ROS_DOMAIN_ID>).
  explicit Buffer(std::string segment = std::string()) : segment_(std::move(segment)) {
    std::lock_guard<std::mutex> lock(mutex_);
    (void)try_attach();
  }
  ~Buffer() { shmtf_detach(reader_); }
  Buffer(const Buffer &) = delete;
  Buffer &operator=(const Buffer &) = delete;

  /// Whether the segment is mapped (the writer has created it).
  bool isAttached() {
    std::lock_guard<std::mutex> lock(mutex_);
    return try_attach();
  }

  // ---- tf2_ros::Buffer / tf2::BufferCore

  /// The transform mapping points in source_frame into target_frame at `time` (0: latest).
  /// With a timeout, waits up to it for the transform to become available, then looks it
  /// up (throwing the lookup's error if it still fails), as tf2_ros::Buffer does.
  TransformStamped lookupTransform(const std::string &target_frame,
                                   const std::string &source_frame, Time time,
                                   Timeout timeout = Timeout()) {
    if (timeout.duration().count() > 0) (void)canTransform(target_frame, source_frame, time, timeout);
    shmtf_transform t;
    call([&](shmtf_reader *r) {
      return shmtf_lookup_transform(r, target_frame.c_str(), source_frame.c_str(),
                                    time.nanoseconds(), &t);
    });
    return to_msg(t, target_frame, source_frame);
  }

  /// tf2's full lookup: source_frame at source_time into fixed_frame, then fixed_frame into
  /// target_frame at target_time.
  TransformStamped lookupTransform(const std::string &target_frame, Time target_time,
                                   const std::string &source_frame, Time source_time,
                                   const std::string &fixed_frame, Timeout timeout = Timeout()) {
    if (timeout.duration().count() > 0)
      (void)canTransform(target_frame, target_time, source_frame, source_time, fixed_frame, timeout);
    shmtf_transform t;
    call([&](shmtf_reader *r) {
      return shmtf_lookup_transform_full(r, target_frame.c_str(), target_time.nanoseconds(),
                                         source_frame.c_str(), source_time.nanoseconds(),
                                         fixed_frame.c_str(), &t);
    });
    return to_msg(t, target_frame, source_frame);
  }

  /// Whether the lookup would succeed, waiting up to `timeout`; tf2's error text in *errstr.
  bool canTransform(const std::string &target_frame, const std::string &source_frame, Time time,
                    Timeout timeout = Timeout(), std::string *errstr = nullptr) {
    return poll(timeout, errstr, [&](shmtf_reader *r) {
      return shmtf_can_transform(r, target_frame.c_str(), source_frame.c_str(), time.nanoseconds());
    });
  }
  bool canTransform(const std::string &target_frame, const std::string &source_frame, Time time,
                    std::string *errstr) {
    return canTransform(target_frame, source_frame, time, Timeout(), errstr);
  }
  bool canTransform(const std::string &target_frame, Time target_time,
                    const std::string &source_frame, Time source_time,
                    const std::string &fixed_frame, Timeout timeout = Timeout(),
                    std::string *errstr = nullptr) {
    return poll(timeout, errstr, [&](shmtf_reader *r) {
      return shmtf_can_transform_full(r, target_frame.c_str(), target_time.nanoseconds(),
                                      source_frame.c_str(), source_time.nanoseconds(),
                                      fixed_frame.c_str());
    });
  }

  /// tf2's allFramesAsYAML / allFramesAsString, byte for byte. Before the writer has created
  /// the segment, those of an empty tf2 buffer ("[]" and "").
  std::string allFramesAsYAML() { return text(true); }
  std::string allFramesAsString() { return text(false); }

  /// Names of every frame the segment knows, in tf2's id order (tf2 _getFrameStrings).
  std::vector<std::string> getAllFrameNames() {
    std::vector<std::string> names;
    call([&](shmtf_reader *r) {
      size_t n = 0;
      int rc = shmtf_frame_count(r, &n);
      if (rc != SHMTF_OK) return rc;
      std::vector<shmtf_frame_info> info(n);
      rc = shmtf_frames(r, info.data(), info.size(), &n);
      if (rc != SHMTF_OK) return rc;
      for (size_t i = 0; i < n && i < info.size(); i++) names.emplace_back(info[i].name);
      return rc;
    });
    return names;
  }
  /// Whether the segment knows a frame of that name (tf2 _frameExists).
  bool frameExists(const std::string &frame) {
    for (const auto &n : getAllFrameNames())
      if (n == frame) return true;
    return false;
  }

  // ---- the Managed Transform Buffer's conveniences: no exceptions, an empty optional

  /// The transform, or std::nullopt when it is not available within `timeout` (the reason is
  /// then in lastError()).
  std::optional<TransformStamped> getTransform(const std::string &target_frame,
                                               const std::string &source_frame, Time time,
                                               Timeout timeout = Timeout()) {
    try {
      return lookupTransform(target_frame, source_frame, time, timeout);
    } catch (const TransformException &e) {
      last_error_ = e.what();
      return std::nullopt;
    }
  }
  /// The latest transform (time 0), or std::nullopt.
  std::optional<TransformStamped> getLatestTransform(const std::string &target_frame,
                                                     const std::string &source_frame) {
    return getTransform(target_frame, source_frame, Time(0));
  }
  /// Why the last getTransform / getLatestTransform / transformPointcloud returned nothing.
  const std::string &lastError() const noexcept { return last_error_; }

  // ---- batches

  /// One frame pair at many stamps: bit for bit what lookupTransform gives at each.
  std::vector<Transform> lookupMany(const std::string &target_frame,
                                    const std::string &source_frame,
                                    const std::vector<std::int64_t> &stamps_ns) {
    std::vector<Transform> out(stamps_ns.size());
    std::vector<double> t(3 * stamps_ns.size()), q(4 * stamps_ns.size());
    lookupMany(target_frame, source_frame, stamps_ns.data(), stamps_ns.size(), t.data(), q.data());
    for (size_t i = 0; i < out.size(); i++) {
      std::memcpy(out[i].translation.data(), &t[3 * i], sizeof(double) * 3);
      std::memcpy(out[i].rotation.data(), &q[4 * i], sizeof(double) * 4);
    }
    return out;
  }
  /// Into caller-owned arrays: translations (n x 3) and rotations (n x 4, x y z w).
  void lookupMany(const std::string &target_frame, const std::string &source_frame,
                  const std::int64_t *stamps_ns, size_t n, double *translations,
                  double *rotations) {
    call([&](shmtf_reader *r) {
      return shmtf_lookup_many(r, target_frame.c_str(), source_frame.c_str(), stamps_ns, n,
                               translations, rotations);
    });
  }

  /// Map n points (x y z, n x 3) from source_frame into target_frame, point i at
  /// stamps_ns[i] (n_stamps == n: deskew) or all at stamps_ns[0] (n_stamps == 1).
  void transformPoints(const std::string &target_frame, const std::string &source_frame,
                       const std::int64_t *stamps_ns, size_t n_stamps, const double *points,
                       size_t n, double *out) {
    call([&](shmtf_reader *r) {
      return shmtf_transform_points(r, target_frame.c_str(), source_frame.c_str(), stamps_ns,
                                    n_stamps, points, n, out);
    });
  }

#ifdef SHMTF_HAVE_SENSOR_MSGS
  /// The Managed Transform Buffer's transformPointcloud: cloud_in (in its header's frame)
  /// into target_frame at `time`, into cloud_out (every other field copied through). Returns
  /// false (reason in lastError()) when the transform is not available within `timeout`.
  bool transformPointcloud(const std::string &target_frame,
                           const sensor_msgs::msg::PointCloud2 &cloud_in,
                           sensor_msgs::msg::PointCloud2 &cloud_out, Time time,
                           Timeout timeout = Timeout()) {
    const std::int64_t stamp = time.nanoseconds();
    return cloud(target_frame, cloud_in, cloud_out, &stamp, 1, time, timeout);
  }
  /// Deskew: point i of cloud_in at point_stamps_ns[i] (one stamp per point).
  bool transformPointcloud(const std::string &target_frame,
                           const sensor_msgs::msg::PointCloud2 &cloud_in,
                           sensor_msgs::msg::PointCloud2 &cloud_out,
                           const std::vector<std::int64_t> &point_stamps_ns,
                           Timeout timeout = Timeout()) {
    const size_t n = static_cast<size_t>(cloud_in.width) * cloud_in.height;
    if (point_stamps_ns.size() != n) {
      last_error_ = "point_stamps_ns must hold one stamp per point";
      return false;
    }
    if (n == 0) {
      cloud_out = cloud_in;
      cloud_out.header.frame_id = target_frame;
      return true;
    }
    std::int64_t newest = point_stamps_ns[0];
    for (auto s : point_stamps_ns) newest = s > newest ? s : newest;
    return cloud(target_frame, cloud_in, cloud_out, point_stamps_ns.data(), n, Time(newest),
                 timeout);
  }
#endif

 private:
  std::string segment_;
  shmtf_reader *reader_ = nullptr;
  std::mutex mutex_;
  std::string last_error_;

  // SHMTF_OK once attached, else shmtf_attach's status (its message in shmtf_last_error()).
  int attach_status() {
    if (reader_) return SHMTF_OK;
    return shmtf_attach(segment_.empty() ? nullptr : segment_.c_str(), &reader_);
  }
  bool try_attach() { return attach_status() == SHMTF_OK; }

  // Run fn(reader) under the lock; throw tf2's exception for a failure.
  template <class F>
  void call(F &&fn) {
    int rc;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      rc = attach_status();
      if (rc == SHMTF_OK) rc = fn(reader_);
      if (rc == SHMTF_OK) return;
    }
    throw_status(rc);
  }

  // Try fn(reader) until it succeeds or `timeout` passes on the writer's time, sleeping on the
  // segment's notify word in between (shmtf.h, "waiting for new data"): the lock is held for
  // the tries, not the sleeps, which use a waiter of their own.
  template <class F>
  bool poll(Timeout timeout, std::string *errstr, F &&fn) {
    shmtf_deadline deadline;
    shmtf_deadline_start(&deadline, timeout.duration().count());
    shmtf_waiter *waiter = nullptr;
    struct Closer {
      shmtf_waiter *&w;
      ~Closer() { shmtf_waiter_close(w); }
    } closer{waiter};
    for (;;) {
      uint32_t last = 0;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        int rc = attach_status();
        if (rc == SHMTF_OK && (!waiter || shmtf_waiter_superseded(waiter))) {
          shmtf_waiter_close(waiter); // none yet, or the reader re-attached to a new writer
          waiter = nullptr;
          (void)shmtf_waiter_open(reader_, &waiter); // without one: the 1 ms poll
        }
        last = shmtf_waiter_word(waiter); // before the try: a store after it wakes the wait
        if (rc == SHMTF_OK) rc = fn(reader_);
        if (rc == SHMTF_OK) return true;
        if (shmtf_deadline_expired(&deadline, waiter)) {
          if (errstr) *errstr = shmtf_last_error();
          return false;
        }
      }
      shmtf_wait(waiter, last, &deadline);
    }
  }

  std::string text(bool yaml) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const int rc = attach_status();
      if (rc == SHMTF_E_NOT_FOUND || rc == SHMTF_E_STARTING) return yaml ? "[]" : "";
    }
    std::string out;
    call([&](shmtf_reader *r) {
      char *t = nullptr;
      int rc = yaml ? shmtf_all_frames_as_yaml(r, &t) : shmtf_all_frames_as_string(r, &t);
      if (rc == SHMTF_OK) out = t;
      shmtf_free(t);
      return rc;
    });
    return out;
  }

  static TransformStamped to_msg(const shmtf_transform &t, const std::string &target,
                                 const std::string &source) {
#ifdef SHMTF_HAVE_GEOMETRY_MSGS
    // every field is set below: skip the generated constructor's defaults (its two
    // `frame_id = ""` assignments were a tenth of a latest lookup)
    TransformStamped m(rosidl_runtime_cpp::MessageInitialization::SKIP);
#else
    TransformStamped m;
#endif
    std::int64_t sec = t.stamp_ns / 1000000000LL, nsec = t.stamp_ns % 1000000000LL;
    if (nsec < 0) {  // floor division, as tf2_ros's toMsg
      nsec += 1000000000LL;
      sec -= 1;
    }
    m.header.stamp.sec = static_cast<std::int32_t>(sec);
    m.header.stamp.nanosec = static_cast<std::uint32_t>(nsec);
    m.header.frame_id = target;
    m.child_frame_id = source;
    m.transform.translation.x = t.translation[0];
    m.transform.translation.y = t.translation[1];
    m.transform.translation.z = t.translation[2];
    m.transform.rotation.x = t.rotation[0];
    m.transform.rotation.y = t.rotation[1];
    m.transform.rotation.z = t.rotation[2];
    m.transform.rotation.w = t.rotation[3];
    return m;
  }

#ifdef SHMTF_HAVE_SENSOR_MSGS
  bool cloud(const std::string &target, const sensor_msgs::msg::PointCloud2 &in,
             sensor_msgs::msg::PointCloud2 &out, const std::int64_t *stamps, size_t n_stamps,
             Time wait_time, Timeout timeout) {
    using sensor_msgs::msg::PointField;
    int off[3] = {-1, -1, -1}, type[3] = {0, 0, 0};
    for (const auto &f : in.fields) {
      int k = f.name == "x" ? 0 : f.name == "y" ? 1 : f.name == "z" ? 2 : -1;
      if (k < 0) continue;
      off[k] = static_cast<int>(f.offset);
      type[k] = f.datatype;
    }
    for (int k = 0; k < 3; k++) {
      if (off[k] < 0 || (type[k] != PointField::FLOAT32 && type[k] != PointField::FLOAT64)) {
        last_error_ = "the cloud needs x, y and z fields of type FLOAT32 or FLOAT64";
        return false;
      }
    }
    if (in.is_bigendian) {
      last_error_ = "big-endian clouds are not supported";
      return false;
    }
    const size_t n = static_cast<size_t>(in.width) * in.height;
    const size_t step = in.point_step;
    if (in.data.size() < n * step) {
      last_error_ = "the cloud's data is shorter than width * height * point_step";
      return false;
    }
    const std::string &source = in.header.frame_id;
    if (timeout.duration().count() > 0 && !canTransform(target, source, wait_time, timeout, &last_error_))
      return false;
    std::vector<double> pts(3 * n);
    const std::uint8_t *src = in.data.data();
    for (size_t i = 0; i < n; i++)
      for (int k = 0; k < 3; k++) pts[3 * i + k] = read(src + i * step + off[k], type[k]);
    try {
      transformPoints(target, source, stamps, n_stamps, pts.data(), n, pts.data());
    } catch (const TransformException &e) {
      last_error_ = e.what();
      return false;
    }
    if (&out != &in) out = in;
    out.header.frame_id = target;
    std::uint8_t *dst = out.data.data();
    for (size_t i = 0; i < n; i++)
      for (int k = 0; k < 3; k++) write(dst + i * step + off[k], type[k], pts[3 * i + k]);
    return true;
  }
  static double read(const std::uint8_t *p, int type) {
    if (type == sensor_msgs::msg::PointField::FLOAT32) {
      float f;
      std::memcpy(&f, p, sizeof f);
      return f;
    }
    double d;
    std::memcpy(&d, p, sizeof d);
    return d;
  }
  static void write(std::uint8_t *p, int type, double v) {
    if (type == sensor_msgs::msg::PointField::FLOAT32) {
      float f = static_cast<float>(v);
      std::memcpy(p, &f, sizeof f);
    } else {
      std::memcpy(p, &v, sizeof v);
    }
  }
#endif
};

}  // namespace shmtf

#endif  // SHMTF_BUFFER_HPP
