// cloud: shmtf::Buffer::transformPointcloud on a sensor_msgs::msg::PointCloud2 whose x, y, z are
// float32 at offsets 0, 4, 8 with an intensity float32 at 12 and a float64 "t" at 16 (a stamp
// offset per point, for deskew). Prints each output point (x y z intensity t) as hex floats.
//   cloud SEGMENT TARGET SOURCE STAMP_NS N [deskew]
#include <shmtf/buffer.hpp>

#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

int main(int argc, char **argv) {
  if (argc < 6) return 2;
  shmtf::Buffer buf(argv[1]);
  const std::string target = argv[2], source = argv[3];
  const long long stamp = std::atoll(argv[4]);
  const unsigned n = static_cast<unsigned>(std::atoi(argv[5]));
  const bool deskew = argc > 6;
  sensor_msgs::msg::PointCloud2 in, out;
  in.header.frame_id = source;
  in.height = 1;
  in.width = n;
  in.point_step = 24;
  in.row_step = 24 * n;
  in.is_dense = true;
  auto field = [](const char *name, std::uint32_t off, std::uint8_t type) {
    sensor_msgs::msg::PointField f;
    f.name = name;
    f.offset = off;
    f.datatype = type;
    f.count = 1;
    return f;
  };
  using sensor_msgs::msg::PointField;
  in.fields = {field("x", 0, PointField::FLOAT32), field("y", 4, PointField::FLOAT32),
               field("z", 8, PointField::FLOAT32), field("intensity", 12, PointField::FLOAT32),
               field("t", 16, PointField::FLOAT64)};
  in.data.resize(in.row_step);
  std::vector<std::int64_t> stamps(n);
  for (unsigned i = 0; i < n; i++) {
    float p[4] = {0.5f * i, -0.25f * i, 1.0f + i, 100.0f + i};
    double t = 1e-3 * i;
    std::memcpy(&in.data[24 * i], p, sizeof p);
    std::memcpy(&in.data[24 * i + 16], &t, sizeof t);
    stamps[i] = stamp + 1000000LL * i;
  }
  const bool ok = deskew ? buf.transformPointcloud(target, in, out, stamps)
                         : buf.transformPointcloud(target, in, out, shmtf::Time(stamp));
  if (!ok) {
    std::printf("error\t%s\n", buf.lastError().c_str());
    return 0;
  }
  std::printf("ok\t%s\n", out.header.frame_id.c_str());
  for (unsigned i = 0; i < n; i++) {
    float p[4];
    double t;
    std::memcpy(p, &out.data[24 * i], sizeof p);
    std::memcpy(&t, &out.data[24 * i + 16], sizeof t);
    std::printf("%a\t%a\t%a\t%a\t%a\n", p[0], p[1], p[2], p[3], t);
  }
  return 0;
}
