// A C++ program of an ament_cmake package that found shmtf with find_package(shmtf): it looks
// up map <- odom at the latest time in the segment named on its command line.
#include <shmtf/buffer.hpp>
#include <cstdio>
int main(int argc, char **argv) {
  shmtf::Buffer buffer(argc > 1 ? argv[1] : "");
  try {
    auto t = buffer.lookupTransform("map", "odom", shmtf::TimePointZero);
    std::printf("%s %s %.17g %.17g %.17g %d %u\n", t.header.frame_id.c_str(), t.child_frame_id.c_str(),
                t.transform.translation.x, t.transform.translation.y, t.transform.translation.z,
                t.header.stamp.sec, t.header.stamp.nanosec);
  } catch (const shmtf::TransformException &e) {
    std::printf("error %s\n", e.what());
    return 1;
  }
  return 0;
}
