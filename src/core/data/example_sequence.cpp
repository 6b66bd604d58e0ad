// The hand-built V2X-Seq-SPD example (see example_sequence.h). Geometry is analytic: the ego
// follows a straight approach, a quarter-circle left turn and a straight exit; the other agents
// move at constant velocity. Points are sampled on box surfaces and the ground (no ray casting:
// the synthetic generator does that), with a fixed seed so that every run writes the same files.
#include "dh_vlm/data/example_sequence.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/data/spd_writer.h"

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <random>

namespace dh_vlm
{
namespace data
{
namespace
{
// Intersection centre in world coordinates; lanes are 3.5 m wide, the junction spans +-7 m.
const Eigen::Vector2d kCenter(100.0, 50.0);
constexpr double kLaneHalf = 1.75;
constexpr double kJunctionHalf = 7.0;
constexpr double kArmLength = 50.0;
constexpr double kEgoSpeed = 6.0;  // m/s
constexpr double kTurnRadius = kJunctionHalf + kLaneHalf;
constexpr double kApproach = 23.0;  // straight metres before the turn starts
constexpr std::int64_t kStartUs = 1626155123800000;
constexpr std::int64_t kInfraDelayUs = 30000;
constexpr double kRange = 60.0;

Eigen::Isometry3d pose(double x, double y, double z, double yaw)
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(x, y, z);
  return t;
}

// Ego novatel pose (on the ground plane, 0.4 m up) after driving s metres.
Eigen::Isometry3d egoNovatel(double s)
{
  const Eigen::Vector2d start(kCenter.x() - kJunctionHalf - kApproach, kCenter.y() - kLaneHalf);
  const double arc = M_PI / 2.0 * kTurnRadius;
  if (s <= kApproach)
    return pose(start.x() + s, start.y(), 0.4, 0.0);
  const Eigen::Vector2d arc_center(kCenter.x() - kJunctionHalf, kCenter.y() + kJunctionHalf);
  if (s <= kApproach + arc)
  {
    const double a = (s - kApproach) / kTurnRadius;
    return pose(arc_center.x() + kTurnRadius * std::sin(a), arc_center.y() - kTurnRadius * std::cos(a), 0.4, a);
  }
  return pose(kCenter.x() + kLaneHalf, kCenter.y() + kJunctionHalf + (s - kApproach - arc), 0.4, M_PI / 2.0);
}

const Eigen::Isometry3d& lidarToNovatel()
{
  static const Eigen::Isometry3d t = pose(1.2, 0.0, 1.5, 0.5 * M_PI / 180.0);
  return t;
}

// The true infrastructure virtual-lidar pose: a 6 m pole at the south-east corner, looking at
// the junction centre.
const Eigen::Isometry3d& infraTrue()
{
  static const Eigen::Isometry3d t = pose(kCenter.x() + 10.0, kCenter.y() - 10.0, 6.0, 3.0 * M_PI / 4.0);
  return t;
}

struct Agent
{
  std::string track_id;
  ObjectClass type;
  Eigen::Vector2d start;
  Eigen::Vector2d velocity;
  double yaw;
  double l, w, h;
};

std::vector<Agent> agents()
{
  return {
      {"1", ObjectClass::kCar, kCenter + Eigen::Vector2d(40.0, kLaneHalf), Eigen::Vector2d(-5.0, 0.0), M_PI, 4.5, 1.8,
       1.5},
      {"2", ObjectClass::kCar, kCenter + Eigen::Vector2d(-kLaneHalf, 14.0), Eigen::Vector2d::Zero(), -M_PI / 2.0, 4.6,
       1.9, 1.6},
      {"3", ObjectClass::kPedestrian, kCenter + Eigen::Vector2d(8.5, -6.0), Eigen::Vector2d(0.0, 1.0), M_PI / 2.0, 0.6,
       0.6, 1.7},
  };
}

Box3d agentBoxWorld(const Agent& a, double t_s)
{
  Box3d b;
  const Eigen::Vector2d xy = a.start + a.velocity * t_s;
  b.center = Eigen::Vector3d(xy.x(), xy.y(), a.h / 2.0);
  b.l = a.l;
  b.w = a.w;
  b.h = a.h;
  b.yaw = a.yaw;
  return b;
}

// Points on the ground disk around the sensor and on the visible-ish faces (sides and top) of
// each box, all in the sensor frame. Per-point times spread over the 100 ms sweep ending at t.
PointCloud sampleCloud(const Eigen::Isometry3d& sensor_to_world, const std::vector<Box3d>& world_boxes, double t_end_s,
                       bool with_time, std::mt19937& rng)
{
  std::uniform_real_distribution<double> u(0.0, 1.0);
  PointCloud cloud;
  const Eigen::Isometry3d world_to_sensor = sensor_to_world.inverse();
  const auto add = [&](const Eigen::Vector3d& world, float intensity)
  {
    const Eigen::Vector3d p = world_to_sensor * world;
    if (p.head<2>().norm() > kRange)
      return;
    cloud.points.push_back(p.cast<float>());
    cloud.intensity.push_back(intensity);
    if (with_time)
    {
      const double azimuth = std::atan2(p.y(), p.x());
      cloud.timestamp.push_back(t_end_s - 0.1 + 0.1 * (azimuth + M_PI) / (2.0 * M_PI));
    }
  };
  const Eigen::Vector3d origin = sensor_to_world.translation();
  for (int i = 0; i < 1500; ++i)
  {
    const double r = 40.0 * std::sqrt(u(rng));
    const double a = 2.0 * M_PI * u(rng);
    add(Eigen::Vector3d(origin.x() + r * std::cos(a), origin.y() + r * std::sin(a), 0.0),
        static_cast<float>(std::floor(20.0 + 20.0 * u(rng))));
  }
  for (const Box3d& b : world_boxes)
  {
    const int n = static_cast<int>(40.0 * (b.l * b.h + b.w * b.h + b.l * b.w)) + 20;
    const double c = std::cos(b.yaw);
    const double s = std::sin(b.yaw);
    for (int i = 0; i < n; ++i)
    {
      // Face: 0/1 = +-x sides, 2/3 = +-y sides, 4 = top.
      const int face = static_cast<int>(u(rng) * 5.0) % 5;
      double x = (u(rng) - 0.5) * b.l;
      double y = (u(rng) - 0.5) * b.w;
      double z = (u(rng) - 0.5) * b.h;
      if (face == 0 || face == 1)
        x = (face == 0 ? 0.5 : -0.5) * b.l;
      else if (face == 2 || face == 3)
        y = (face == 2 ? 0.5 : -0.5) * b.w;
      else
        z = 0.5 * b.h;
      add(b.center + Eigen::Vector3d(c * x - s * y, s * x + c * y, z),
          static_cast<float>(std::floor(80.0 + 120.0 * u(rng))));
    }
  }
  return cloud;
}

// LiDAR (x forward, y left, z up) -> camera (x right, y down, z forward), camera 0.1 m under the lidar.
Eigen::Isometry3d lidarToCamera()
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  t.translation() = Eigen::Vector3d(0.0, -0.1, 0.0);
  return t;
}

CameraIntrinsic exampleIntrinsic()
{
  CameraIntrinsic k;
  k.K << 200.0, 0.0, 160.0, 0.0, 200.0, 90.0, 0.0, 0.0, 1.0;
  k.D = {0.0, 0.0, 0.0, 0.0, 0.0};
  k.width = 320;
  k.height = 180;
  return k;
}

// Camera data: boxes projected with the pinhole model; a box counts when all its corners are in
// front of the camera and its projection overlaps the image.
SpdCameraData makeCamera(const std::vector<Label>& lidar_labels, std::int64_t stamp_us)
{
  SpdCameraData cam;
  cam.image_timestamp_us = stamp_us;
  cam.intrinsic = exampleIntrinsic();
  cam.lidar_to_camera = lidarToCamera();
  cam.image = cv::Mat(cam.intrinsic.height, cam.intrinsic.width, CV_8UC3, cv::Scalar(90, 90, 90));
  cv::rectangle(cam.image, cv::Point(0, 0), cv::Point(cam.intrinsic.width, cam.intrinsic.height / 2),
                cv::Scalar(200, 160, 120), cv::FILLED);
  for (const Label& l : lidar_labels)
  {
    double xmin = 1e9, ymin = 1e9, xmax = -1e9, ymax = -1e9;
    bool in_front = true;
    for (const auto& corner : boxCorners(l.box))
    {
      const Eigen::Vector3d pc = cam.lidar_to_camera * corner;
      if (pc.z() < 0.5)
      {
        in_front = false;
        break;
      }
      const Eigen::Vector3d uv = cam.intrinsic.K * pc;
      xmin = std::min(xmin, uv.x() / uv.z());
      xmax = std::max(xmax, uv.x() / uv.z());
      ymin = std::min(ymin, uv.y() / uv.z());
      ymax = std::max(ymax, uv.y() / uv.z());
    }
    if (!in_front)
      continue;
    xmin = std::max(0.0, xmin);
    ymin = std::max(0.0, ymin);
    xmax = std::min<double>(cam.intrinsic.width - 1, xmax);
    ymax = std::min<double>(cam.intrinsic.height - 1, ymax);
    if (xmax <= xmin || ymax <= ymin)
      continue;
    Label c = l;
    c.box_2d = {xmin, ymin, xmax, ymax};
    cam.labels.push_back(c);
    cv::rectangle(cam.image, cv::Point(static_cast<int>(xmin), static_cast<int>(ymin)),
                  cv::Point(static_cast<int>(xmax), static_cast<int>(ymax)), cv::Scalar(40, 40, 200), cv::FILLED);
  }
  return cam;
}

std::vector<Eigen::Vector2d> line(const Eigen::Vector2d& a, const Eigen::Vector2d& b, int n = 6)
{
  std::vector<Eigen::Vector2d> out;
  for (int i = 0; i < n; ++i)
    out.push_back(a + (b - a) * (static_cast<double>(i) / (n - 1)));
  return out;
}

// Offset a polyline sideways (positive = left of its direction).
std::vector<Eigen::Vector2d> offsetLine(const std::vector<Eigen::Vector2d>& pts, double d)
{
  std::vector<Eigen::Vector2d> out;
  for (std::size_t i = 0; i < pts.size(); ++i)
  {
    const Eigen::Vector2d dir = (pts[std::min(i + 1, pts.size() - 1)] - pts[i == 0 ? 0 : i - 1]).normalized();
    out.push_back(pts[i] + d * Eigen::Vector2d(-dir.y(), dir.x()));
  }
  return out;
}

MapLane lane(const std::string& id, const std::vector<Eigen::Vector2d>& center, bool in_junction,
             const std::string& turn)
{
  MapLane l;
  l.id = id;
  l.lane_type = "CITY_DRIVING";
  l.turn_direction = turn;
  l.is_intersection = in_junction;
  l.has_traffic_control = true;
  l.centerline = center;
  l.left_boundary = offsetLine(center, kLaneHalf);
  l.right_boundary = offsetLine(center, -kLaneHalf);
  return l;
}

HdMap exampleMap()
{
  HdMap map;
  map.location = kExampleMapLocation;
  const double j = kJunctionHalf;
  const double e = kJunctionHalf + kArmLength;
  const double h = kLaneHalf;
  const Eigen::Vector2d c = kCenter;
  // Arms: eastbound (EB), westbound (WB), northbound (NB), southbound (SB); _in enters the junction.
  map.lanes.push_back(lane("EB_in", line(c + Eigen::Vector2d(-e, -h), c + Eigen::Vector2d(-j, -h)), false, "NO_TURN"));
  map.lanes.push_back(lane("EB_out", line(c + Eigen::Vector2d(j, -h), c + Eigen::Vector2d(e, -h)), false, "NO_TURN"));
  map.lanes.push_back(lane("WB_in", line(c + Eigen::Vector2d(e, h), c + Eigen::Vector2d(j, h)), false, "NO_TURN"));
  map.lanes.push_back(lane("WB_out", line(c + Eigen::Vector2d(-j, h), c + Eigen::Vector2d(-e, h)), false, "NO_TURN"));
  map.lanes.push_back(lane("NB_in", line(c + Eigen::Vector2d(h, -e), c + Eigen::Vector2d(h, -j)), false, "NO_TURN"));
  map.lanes.push_back(lane("NB_out", line(c + Eigen::Vector2d(h, j), c + Eigen::Vector2d(h, e)), false, "NO_TURN"));
  map.lanes.push_back(lane("SB_in", line(c + Eigen::Vector2d(-h, e), c + Eigen::Vector2d(-h, j)), false, "NO_TURN"));
  map.lanes.push_back(lane("SB_out", line(c + Eigen::Vector2d(-h, -j), c + Eigen::Vector2d(-h, -e)), false, "NO_TURN"));
  map.lanes.push_back(
      lane("EB_straight", line(c + Eigen::Vector2d(-j, -h), c + Eigen::Vector2d(j, -h)), true, "NO_TURN"));
  std::vector<Eigen::Vector2d> arc;
  const Eigen::Vector2d arc_center = c + Eigen::Vector2d(-j, j);
  for (int i = 0; i <= 8; ++i)
  {
    const double a = M_PI / 2.0 * i / 8.0;
    arc.push_back(arc_center + kTurnRadius * Eigen::Vector2d(std::sin(a), -std::cos(a)));
  }
  map.lanes.push_back(lane("EB_left", arc, true, "LEFT"));
  const auto link = [&map](const std::string& from, const std::string& to)
  {
    for (auto& l : map.lanes)
    {
      if (l.id == from)
        l.successors.push_back(to);
      if (l.id == to)
        l.predecessors.push_back(from);
    }
  };
  link("EB_in", "EB_straight");
  link("EB_in", "EB_left");
  link("EB_straight", "EB_out");
  link("EB_left", "NB_out");
  for (auto& l : map.lanes)
  {
    // Opposite-direction neighbours on each road.
    if (l.id == "EB_in")
      l.l_neighbor_id = "WB_out";
    if (l.id == "WB_in")
      l.l_neighbor_id = "EB_out";
  }
  const auto rect = [&c](const std::string& id, double x0, double y0, double x1, double y1)
  {
    return MapPolygon{id,
                      {c + Eigen::Vector2d(x0, y0), c + Eigen::Vector2d(x1, y0), c + Eigen::Vector2d(x1, y1),
                       c + Eigen::Vector2d(x0, y1)}};
  };
  map.junctions.push_back(rect("J0", -j, -j, j, j));
  map.crosswalks.push_back(rect("CW_east", j + 0.5, -j, j + 3.5, j));
  map.crosswalks.push_back(rect("CW_west", -j - 3.5, -j, -j - 0.5, j));
  map.crosswalks.push_back(rect("CW_north", -j, j + 0.5, j, j + 3.5));
  map.crosswalks.push_back(rect("CW_south", -j, -j - 3.5, j, -j - 0.5));
  map.stop_lines.push_back(
      MapPolygon{"SL_EB", {c + Eigen::Vector2d(-j - 4.0, -2 * h), c + Eigen::Vector2d(-j - 4.0, 0.0)}});
  map.stop_lines.push_back(
      MapPolygon{"SL_SB", {c + Eigen::Vector2d(0.0, j + 4.0), c + Eigen::Vector2d(-2 * h, j + 4.0)}});
  return map;
}

Label makeLabel(const Agent& a, const Box3d& box, const std::string& token)
{
  Label l;
  l.token = token;
  l.type = a.type;
  l.type_name = objectClassName(a.type);
  l.track_id = a.track_id;
  l.box = box;
  l.alpha = 0.0;
  return l;
}

bool inRange(const Box3d& box)
{
  return box.center.head<2>().norm() <= kRange;
}
}  // namespace

std::string writeExampleSpd(const std::string& dir, int frames)
{
  ExampleSpdOptions options;
  options.frames = frames;
  return writeExampleSpd(dir, options);
}

std::string writeExampleSpd(const std::string& dir, const ExampleSpdOptions& options)
{
  if (options.frames < 1)
    throw Error("", "frames", "the example needs at least one frame, got " + std::to_string(options.frames));
  const std::string sequence_id = formatSequenceId(0);
  std::mt19937 rng(options.seed);
  SpdWriter writer(dir);
  writer.writeMap(exampleMap());
  writer.beginSequence(sequence_id, kExampleMapLocation);
  const std::vector<Agent> list = agents();
  const SystemErrorOffset offset = options.system_error_offset;
  for (int k = 0; k < options.frames; ++k)
  {
    const std::int64_t veh_us = kStartUs + 100000LL * k;
    // ~30 ms later, with a little deterministic jitter as real roadside clocks show.
    const std::int64_t inf_us = veh_us + kInfraDelayUs + 1000LL * (k % 3);
    const double veh_t = (veh_us - kStartUs) * 1e-6;
    const double inf_t = (inf_us - kStartUs) * 1e-6;
    const Eigen::Isometry3d novatel_to_world = egoNovatel(kEgoSpeed * veh_t);
    const Eigen::Isometry3d veh_to_world = vehicleLidarToWorld(lidarToNovatel(), novatel_to_world);
    const std::string fid = formatFrameId(k);

    // Vehicle side at the vehicle time.
    SpdVehicleFrameData vf;
    vf.frame_id = fid;
    vf.pointcloud_timestamp_us = veh_us;
    vf.lidar_to_novatel = lidarToNovatel();
    vf.novatel_to_world = novatel_to_world;
    std::vector<Box3d> veh_world;
    std::vector<Label> coop;
    for (const Agent& a : list)
    {
      const Box3d world = agentBoxWorld(a, veh_t);
      veh_world.push_back(world);
      const Box3d local = transformBox(world, veh_to_world.inverse());
      const Box3d in_infra = transformBox(agentBoxWorld(a, inf_t), infraTrue().inverse());
      const bool veh_sees = inRange(local);
      const bool inf_sees = inRange(in_infra);
      if (veh_sees)
        vf.lidar_labels.push_back(makeLabel(a, local, "veh-" + fid + "-" + a.track_id));
      if (!veh_sees && !inf_sees)
        continue;
      Label c = makeLabel(a, local, "coop-" + fid + "-" + a.track_id);
      c.has_cooperative = true;
      c.cooperative.from_side = veh_sees && inf_sees ? "coop" : (veh_sees ? "veh" : "inf");
      c.cooperative.veh_pointcloud_timestamp_us = veh_sees ? veh_us : -1;
      c.cooperative.inf_pointcloud_timestamp_us = inf_sees ? inf_us : -1;
      c.cooperative.veh_frame_id = veh_sees ? fid : "";
      c.cooperative.inf_frame_id = inf_sees ? fid : "";
      c.cooperative.veh_track_id = veh_sees ? a.track_id : "";
      c.cooperative.inf_track_id = inf_sees ? a.track_id : "";
      c.cooperative.veh_token = veh_sees ? "veh-" + fid + "-" + a.track_id : "";
      c.cooperative.inf_token = inf_sees ? "inf-" + fid + "-" + a.track_id : "";
      coop.push_back(c);
    }
    vf.cloud = sampleCloud(veh_to_world, veh_world, veh_us * 1e-6, true, rng);
    if (options.with_images)
      vf.camera = makeCamera(vf.lidar_labels, veh_us - 5000);
    writer.addVehicleFrame(vf);

    // Infrastructure side at its own time. The calibration written carries the cooperative
    // error that the pair's system_error_offset corrects (SPD convention, vehicle LiDAR frame).
    SpdInfraFrameData inf;
    inf.frame_id = fid;
    inf.pointcloud_timestamp_us = inf_us;
    Eigen::Isometry3d shift = Eigen::Isometry3d::Identity();
    shift.translation() = Eigen::Vector3d(-offset.delta_x, -offset.delta_y, 0.0);
    inf.virtuallidar_to_world = veh_to_world * shift * veh_to_world.inverse() * infraTrue();
    inf.camera_ip = "192.168.0.10";
    inf.camera_id = "example_camera";
    inf.lidar_id = "example_lidar";
    std::vector<Box3d> inf_world;
    for (const Agent& a : list)
    {
      const Box3d world = agentBoxWorld(a, inf_t);
      inf_world.push_back(world);
      const Box3d local = transformBox(world, infraTrue().inverse());
      if (inRange(local))
        inf.lidar_labels.push_back(makeLabel(a, local, "inf-" + fid + "-" + a.track_id));
    }
    inf.cloud = sampleCloud(infraTrue(), inf_world, inf_us * 1e-6, false, rng);
    if (options.with_images)
      inf.camera = makeCamera(inf.lidar_labels, inf_us - 5000);
    writer.addInfrastructureFrame(inf);

    SpdCooperativePairData pair;
    pair.vehicle_frame = fid;
    pair.infrastructure_frame = fid;
    pair.system_error_offset = offset;
    pair.labels = coop;
    writer.addCooperativePair(pair);
  }
  writer.endSequence();
  // A single sequence serves every part of the split so that each tool finds data.
  SpdSplit split;
  for (SpdSplitPart* part :
       {&split.batch_split, &split.vehicle_split, &split.infrastructure_split, &split.cooperative_split})
  {
    part->train = {sequence_id};
    part->val = {sequence_id};
  }
  writer.setSplit(split);
  writer.finish();
  return sequence_id;
}

}  // namespace data
}  // namespace dh_vlm
