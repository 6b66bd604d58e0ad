// Activation figure (activation_figure.h).
#include "dh_vlm/evaluation/activation_figure.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/types.h"

namespace dh_vlm
{
namespace evaluation
{
namespace
{
constexpr int kBanner = 28;  // px of title above each panel

// A point (m, vehicle_lidar) in map pixels: x forward up, y left to the left (drawing on the map
// alone clips what lies outside the grid).
cv::Point toPixel(const Eigen::Vector2d& p, const dataset::BevGridConfig& g, int scale)
{
  const double x_max = g.x_min + g.resolution * g.width;
  const double y_max = g.y_min + g.resolution * g.height;
  const double px_per_m = scale / g.resolution;
  return cv::Point(static_cast<int>(std::lround((y_max - p.y()) * px_per_m)),
                   static_cast<int>(std::lround((x_max - p.x()) * px_per_m)));
}

void drawBox(cv::Mat& img, const data::Box3d& box, const dataset::BevGridConfig& g, int scale, const cv::Scalar& colour,
             int thickness)
{
  const auto corners = data::boxCorners(box);
  std::vector<cv::Point> poly;
  for (int i = 0; i < 4; ++i)
    poly.push_back(toPixel(corners[static_cast<std::size_t>(i)].head<2>(), g, scale));
  cv::polylines(img, std::vector<std::vector<cv::Point>>{poly}, true, colour, thickness, cv::LINE_AA);
}

cv::Mat panel(const torch::Tensor& prob, const dataset::Sample& sample, const dataset::BevGridConfig& g, int scale,
              const std::string& title)
{
  const torch::Tensor p = prob.to(torch::kFloat32).contiguous();
  const auto a = p.accessor<float, 2>();  // [iy, ix]
  // Cell (ix, iy) sits at row width - 1 - ix, column height - 1 - iy.
  cv::Mat gray(g.width, g.height, CV_8UC1);
  for (int iy = 0; iy < g.height; ++iy)
    for (int ix = 0; ix < g.width; ++ix)
    {
      const float v = std::min(1.0f, std::max(0.0f, a[iy][ix]));
      gray.at<uint8_t>(g.width - 1 - ix, g.height - 1 - iy) = static_cast<uint8_t>(std::lround(255.0f * v));
    }
  cv::Mat colour;
  cv::applyColorMap(gray, colour, cv::COLORMAP_VIRIDIS);
  cv::Mat big;
  cv::resize(colour, big, cv::Size(g.height * scale, g.width * scale), 0, 0, cv::INTER_NEAREST);
  for (const auto& agent : sample.agents)
  {
    const bool roadside_only = agent.seen_by == dataset::kSeenByInfrastructure;
    drawBox(big, agent.box, g, scale, roadside_only ? cv::Scalar(255, 0, 255) : cv::Scalar(255, 255, 255),
            roadside_only ? 2 : 1);
  }
  data::Box3d ego;
  ego.l = 4.084;
  ego.w = 1.85;
  drawBox(big, ego, g, scale, cv::Scalar(255, 255, 0), 2);
  cv::Mat img(big.rows + kBanner, big.cols, CV_8UC3, cv::Scalar(32, 32, 32));
  big.copyTo(img(cv::Rect(0, kBanner, big.cols, big.rows)));
  cv::putText(img, title, cv::Point(6, kBanner - 8), cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(255, 255, 255), 1,
              cv::LINE_AA);
  return img;
}
}  // namespace

void writeActivationFigure(const ActivationExample& example, const dataset::BevGridConfig& grid,
                           const std::string& path, int scale)
{
  if (!example.found || !example.ego_only.defined() || !example.cooperative.defined())
    throw Error(path, "activation", "no cooperative frame with a roadside-only agent in the activation grid");
  if (scale < 1)
    throw Error(path, "scale", "must be at least 1");
  char buf[160];
  std::snprintf(buf, sizeof(buf), "ego-only: %.1f%% on roadside-only boxes", 100.0 * example.mass_ego_only.share);
  const cv::Mat left = panel(example.ego_only, example.sample, grid, scale, buf);
  std::snprintf(buf, sizeof(buf), "cooperative: %.1f%% on roadside-only boxes", 100.0 * example.mass_cooperative.share);
  const cv::Mat right = panel(example.cooperative, example.sample, grid, scale, buf);
  cv::Mat gap(left.rows, 8, CV_8UC3, cv::Scalar(0, 0, 0));
  cv::Mat out;
  cv::hconcat(std::vector<cv::Mat>{left, gap, right}, out);
  bool ok = false;
  try
  {
    ok = cv::imwrite(path, out);
  }
  catch (const cv::Exception& e)
  {
    throw Error(path, "", std::string("cannot write the figure: ") + e.what());
  }
  if (!ok)
    throw Error(path, "", "cannot write the figure");
}

}  // namespace evaluation
}  // namespace dh_vlm
