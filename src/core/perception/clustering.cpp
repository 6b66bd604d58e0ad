// Grid-based Euclidean clustering and its brute-force reference (clustering.h).
#include "dh_vlm/perception/clustering.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
// Sorts each cluster, orders clusters by first index, applies the size limits.
std::vector<std::vector<int>> finish(std::vector<std::vector<int>> clusters, const ClusteringConfig& config)
{
  std::vector<std::vector<int>> out;
  for (std::vector<int>& c : clusters)
  {
    if (static_cast<int>(c.size()) < config.min_points || static_cast<int>(c.size()) > config.max_points)
    {
      continue;
    }
    std::sort(c.begin(), c.end());
    out.push_back(std::move(c));
  }
  std::sort(out.begin(), out.end(), [](const std::vector<int>& a, const std::vector<int>& b) { return a[0] < b[0]; });
  return out;
}

}  // namespace

std::vector<std::vector<int>> euclideanClusters(const std::vector<Eigen::Vector3f>& points,
                                                const ClusteringConfig& config)
{
  const float tol = static_cast<float>(std::max(config.tolerance, 1e-3));
  const float tol2 = tol * tol;
  float xmin = std::numeric_limits<float>::infinity(), ymin = xmin, xmax = -xmin, ymax = -xmin;
  for (const Eigen::Vector3f& p : points)
  {
    if (p.allFinite())
    {
      xmin = std::min(xmin, p.x());
      xmax = std::max(xmax, p.x());
      ymin = std::min(ymin, p.y());
      ymax = std::max(ymax, p.y());
    }
  }
  if (!(xmin <= xmax))
  {
    return {};
  }
  // Cells at least `tol` wide keep every neighbour within the 3 x 3 columns around a point;
  // wider cells (a huge extent) stay correct, only slower.
  constexpr double kMaxCells = 1 << 24;
  double cell = tol;
  const double extent_cells = (double(xmax - xmin) / cell + 1) * (double(ymax - ymin) / cell + 1);
  if (extent_cells > kMaxCells)
  {
    cell *= std::sqrt(extent_cells / kMaxCells) * 1.01;
  }
  const int nx = static_cast<int>((xmax - xmin) / cell) + 1;
  const int ny = static_cast<int>((ymax - ymin) / cell) + 1;
  // Counting sort of the points by column: start[c] .. start[c + 1] in `order`.
  std::vector<int> cell_of(points.size(), -1);
  std::vector<int> start(static_cast<std::size_t>(nx) * ny + 1, 0);
  for (std::size_t i = 0; i < points.size(); ++i)
  {
    const Eigen::Vector3f& p = points[i];
    if (!p.allFinite())
    {
      continue;
    }
    const int cx = std::min(static_cast<int>((p.x() - xmin) / cell), nx - 1);
    const int cy = std::min(static_cast<int>((p.y() - ymin) / cell), ny - 1);
    cell_of[i] = cx * ny + cy;
    ++start[cell_of[i] + 1];
  }
  for (std::size_t c = 1; c < start.size(); ++c)
  {
    start[c] += start[c - 1];
  }
  std::vector<int> order(start.back());
  {
    std::vector<int> fill(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < points.size(); ++i)
    {
      if (cell_of[i] >= 0)
      {
        order[fill[cell_of[i]]++] = static_cast<int>(i);
      }
    }
  }
  std::vector<std::uint8_t> visited(points.size(), 0);
  std::vector<std::vector<int>> clusters;
  std::vector<int> queue;
  for (std::size_t seed = 0; seed < points.size(); ++seed)
  {
    if (visited[seed] || cell_of[seed] < 0)
    {
      continue;
    }
    queue.clear();
    queue.push_back(static_cast<int>(seed));
    visited[seed] = 1;
    for (std::size_t head = 0; head < queue.size(); ++head)
    {
      const int i = queue[head];
      const Eigen::Vector3f& p = points[i];
      const int cx = cell_of[i] / ny, cy = cell_of[i] % ny;
      for (int ax = std::max(cx - 1, 0); ax <= std::min(cx + 1, nx - 1); ++ax)
      {
        for (int ay = std::max(cy - 1, 0); ay <= std::min(cy + 1, ny - 1); ++ay)
        {
          const int c = ax * ny + ay;
          for (int k = start[c]; k < start[c + 1]; ++k)
          {
            const int j = order[k];
            if (!visited[j] && (points[j] - p).squaredNorm() <= tol2)
            {
              visited[j] = 1;
              queue.push_back(j);
            }
          }
        }
      }
    }
    // Oversized components are dropped later; collecting them whole keeps the limits exact.
    clusters.push_back(queue);
  }
  return finish(std::move(clusters), config);
}

std::vector<std::vector<int>> euclideanClustersReference(const std::vector<Eigen::Vector3f>& points,
                                                         const ClusteringConfig& config)
{
  // The same float arithmetic as the grid version, so that pairs at the tolerance agree.
  const float tol = static_cast<float>(std::max(config.tolerance, 1e-3));
  const float tol2 = tol * tol;
  std::vector<std::uint8_t> visited(points.size(), 0);
  std::vector<std::vector<int>> clusters;
  for (std::size_t seed = 0; seed < points.size(); ++seed)
  {
    if (visited[seed] || !points[seed].allFinite())
    {
      continue;
    }
    std::vector<int> queue{static_cast<int>(seed)};
    visited[seed] = 1;
    for (std::size_t head = 0; head < queue.size(); ++head)
    {
      for (std::size_t j = 0; j < points.size(); ++j)
      {
        if (!visited[j] && points[j].allFinite() && (points[j] - points[queue[head]]).squaredNorm() <= tol2)
        {
          visited[j] = 1;
          queue.push_back(static_cast<int>(j));
        }
      }
    }
    clusters.push_back(queue);
  }
  return finish(std::move(clusters), config);
}

}  // namespace perception
}  // namespace dh_vlm
