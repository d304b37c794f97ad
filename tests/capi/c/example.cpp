// docs/cpp.md's example: tf2_ros::Buffer's calls on shmtf::Buffer, without a TransformListener.
#include <shmtf/buffer.hpp>

#include <chrono>
#include <cstdio>

int main() {
  using namespace std::chrono_literals;
  shmtf::Buffer buffer;  // the host's segment ($SHMTF_SEGMENT, else /shmtf_domain_<ROS_DOMAIN_ID>)

  // tf2_ros: buffer.lookupTransform(target, source, tf2::TimePointZero, timeout); shmtf::TimePoint
  // is tf2::TimePoint's type, so tf2::TimePointZero works too where tf2's headers are included
  try {
    geometry_msgs::msg::TransformStamped t =
        buffer.lookupTransform("map", "base_link", shmtf::TimePointZero, 100ms);
    std::printf("base_link at (%.3f, %.3f) in map\n", t.transform.translation.x,
                t.transform.translation.y);
  } catch (const shmtf::TransformException &e) {  // tf2::TransformException's place
    std::printf("no transform: %s\n", e.what());
  }

  // the Managed Transform Buffer's style: an optional, no exception
  if (auto t = buffer.getLatestTransform("map", "lidar_top")) {
    std::printf("lidar_top stamp %d.%09u\n", t->header.stamp.sec, t->header.stamp.nanosec);
  } else {
    std::printf("no lidar_top yet: %s\n", buffer.lastError().c_str());
  }

  std::printf("%s", buffer.allFramesAsYAML().c_str());
  return 0;
}
