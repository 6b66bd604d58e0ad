// Painter's-algorithm rendering of boxes, ground and lane lines for the synthetic cameras.
#include "dh_vlm/sim/render.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace sim
{
namespace
{
constexpr double kNear = 0.3;

Eigen::Matrix3d cameraAxesInSensor()
{
  // Camera x right, y down, z forward; sensor x forward, y left, z up.
  Eigen::Matrix3d r;
  r.col(0) = Eigen::Vector3d(0.0, -1.0, 0.0);
  r.col(1) = Eigen::Vector3d(0.0, 0.0, -1.0);
  r.col(2) = Eigen::Vector3d(1.0, 0.0, 0.0);
  return r;
}

data::CameraIntrinsic intrinsicFor(int width, int height)
{
  data::CameraIntrinsic k;
  const double f = 0.6 * width;
  k.K << f, 0.0, width / 2.0, 0.0, f, height / 2.0, 0.0, 0.0, 1.0;
  k.D = {0.0, 0.0, 0.0, 0.0, 0.0};
  k.width = width;
  k.height = height;
  return k;
}

// Clips a polygon (camera frame) to z >= kNear.
std::vector<Eigen::Vector3d> clipNear(const std::vector<Eigen::Vector3d>& poly)
{
  std::vector<Eigen::Vector3d> out;
  for (std::size_t i = 0; i < poly.size(); ++i)
  {
    const Eigen::Vector3d& a = poly[i];
    const Eigen::Vector3d& b = poly[(i + 1) % poly.size()];
    const bool ina = a.z() >= kNear;
    const bool inb = b.z() >= kNear;
    if (ina)
    {
      out.push_back(a);
    }
    if (ina != inb)
    {
      const double u = (kNear - a.z()) / (b.z() - a.z());
      out.push_back(a + u * (b - a));
    }
  }
  return out;
}

cv::Point project(const data::CameraIntrinsic& k, const Eigen::Vector3d& p)
{
  const Eigen::Vector3d q = k.K * p;
  // Clamp far outside points so that integer conversion stays safe.
  const double x = std::clamp(q.x() / q.z(), -1e5, 1e5);
  const double y = std::clamp(q.y() / q.z(), -1e5, 1e5);
  return cv::Point(static_cast<int>(std::lround(x)), static_cast<int>(std::lround(y)));
}

void fillPolygon(cv::Mat& img, const data::CameraIntrinsic& k, const std::vector<Eigen::Vector3d>& poly_cam,
                 const cv::Scalar& color)
{
  const auto clipped = clipNear(poly_cam);
  if (clipped.size() < 3)
  {
    return;
  }
  std::vector<cv::Point> pts;
  for (const auto& p : clipped)
  {
    pts.push_back(project(k, p));
  }
  cv::fillConvexPoly(img, pts, color, cv::LINE_8);
}
}  // namespace

CameraRig vehicleCameraRig(int width, int height)
{
  CameraRig rig;
  rig.intrinsic = intrinsicFor(width, height);
  rig.camera_to_sensor.linear() = cameraAxesInSensor();
  rig.camera_to_sensor.translation() = Eigen::Vector3d(1.2, 0.0, -0.3);
  return rig;
}

CameraRig infrastructureCameraRig(int width, int height)
{
  CameraRig rig;
  rig.intrinsic = intrinsicFor(width, height);
  rig.camera_to_sensor.linear() =
      Eigen::AngleAxisd(15.0 * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix() * cameraAxesInSensor();
  rig.camera_to_sensor.translation() = Eigen::Vector3d(0.1, 0.0, -0.2);
  return rig;
}

data::SpdCameraData renderCamera(const CameraRig& rig, const Eigen::Isometry3d& sensor_to_local,
                                 const std::vector<RayBox>& boxes, const std::vector<Polyline3>& lines,
                                 std::vector<data::Label>& labels)
{
  const data::CameraIntrinsic& k = rig.intrinsic;
  const Eigen::Isometry3d camera_to_local = sensor_to_local * rig.camera_to_sensor;
  const Eigen::Isometry3d local_to_camera = camera_to_local.inverse();
  const Eigen::Vector3d cam_pos = camera_to_local.translation();
  cv::Mat img(k.height, k.width, CV_8UC3, cv::Scalar(215, 190, 160));

  // Ground: a large square around the camera.
  std::vector<Eigen::Vector3d> ground;
  for (const auto& c : {Eigen::Vector2d(1, 1), Eigen::Vector2d(-1, 1), Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, -1)})
  {
    ground.push_back(local_to_camera * Eigen::Vector3d(cam_pos.x() + 200.0 * c.x(), cam_pos.y() + 200.0 * c.y(), 0.0));
  }
  fillPolygon(img, k, ground, cv::Scalar(95, 95, 95));
  for (const auto& line : lines)
  {
    for (std::size_t i = 0; i + 1 < line.size(); ++i)
    {
      Eigen::Vector3d a = local_to_camera * line[i];
      Eigen::Vector3d b = local_to_camera * line[i + 1];
      if (a.z() < kNear && b.z() < kNear)
      {
        continue;
      }
      if (a.z() < kNear)
      {
        a = a + (kNear - a.z()) / (b.z() - a.z()) * (b - a);
      }
      else if (b.z() < kNear)
      {
        b = b + (kNear - b.z()) / (a.z() - b.z()) * (a - b);
      }
      cv::line(img, project(k, a), project(k, b), cv::Scalar(230, 230, 230), 2, cv::LINE_8);
    }
  }

  // Boxes back to front, visible faces shaded by a fixed sun direction.
  std::vector<std::size_t> order(boxes.size());
  for (std::size_t i = 0; i < order.size(); ++i)
  {
    order[i] = i;
  }
  std::vector<double> dist(boxes.size());
  for (std::size_t i = 0; i < boxes.size(); ++i)
  {
    dist[i] = (boxes[i].box.center - cam_pos).norm();
  }
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return dist[a] > dist[b]; });
  const Eigen::Vector3d sun = Eigen::Vector3d(0.4, 0.3, 0.87).normalized();
  static const int faces[6][4] = {{0, 1, 2, 3}, {4, 5, 6, 7}, {0, 1, 5, 4}, {1, 2, 6, 5}, {2, 3, 7, 6}, {3, 0, 4, 7}};
  for (std::size_t idx : order)
  {
    const RayBox& rb = boxes[idx];
    const auto corners = data::boxCorners(rb.box);
    const double base = rb.labelled ? std::min(228.0, 60.0 + 280.0 * rb.reflectivity) : 150.0;
    for (const auto& f : faces)
    {
      Eigen::Vector3d centre = Eigen::Vector3d::Zero();
      for (int c : f)
      {
        centre += corners[c] / 4.0;
      }
      const Eigen::Vector3d normal = (centre - rb.box.center).normalized();
      if (normal.dot(cam_pos - centre) <= 0.0)
      {
        continue;
      }
      const double shade = 0.45 + 0.55 * std::max(0.0, normal.dot(sun));
      const double v = std::min(255.0, base * shade);
      const cv::Scalar color = rb.labelled ? cv::Scalar(v * 0.55, v * 0.7, v) : cv::Scalar(v * 0.9, v * 0.9, v * 0.85);
      std::vector<Eigen::Vector3d> poly;
      for (int c : f)
      {
        poly.push_back(local_to_camera * corners[c]);
      }
      fillPolygon(img, k, poly, color);
    }
  }

  data::SpdCameraData cam;
  cam.intrinsic = k;
  cam.lidar_to_camera = rig.camera_to_sensor.inverse();
  for (auto& l : labels)
  {
    double xmin = 1e18;
    double ymin = 1e18;
    double xmax = -1e18;
    double ymax = -1e18;
    bool front = true;
    for (const auto& c : data::boxCorners(l.box))
    {
      const Eigen::Vector3d p = cam.lidar_to_camera * c;
      if (p.z() < kNear)
      {
        front = false;
        break;
      }
      const Eigen::Vector3d q = k.K * p;
      xmin = std::min(xmin, q.x() / q.z());
      xmax = std::max(xmax, q.x() / q.z());
      ymin = std::min(ymin, q.y() / q.z());
      ymax = std::max(ymax, q.y() / q.z());
    }
    if (!front || xmax < 0.0 || ymax < 0.0 || xmin >= k.width || ymin >= k.height)
    {
      continue;
    }
    l.box_2d.xmin = std::max(0.0, xmin);
    l.box_2d.ymin = std::max(0.0, ymin);
    l.box_2d.xmax = std::min(static_cast<double>(k.width - 1), xmax);
    l.box_2d.ymax = std::min(static_cast<double>(k.height - 1), ymax);
    l.truncated_state = (xmin < 0.0 || ymin < 0.0 || xmax > k.width - 1 || ymax > k.height - 1) ? 1 : l.truncated_state;
    cam.labels.push_back(l);
  }
  cam.image = img;
  return cam;
}

}  // namespace sim
}  // namespace dh_vlm
