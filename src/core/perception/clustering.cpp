// Grid-based Euclidean clustering and its brute-force reference (clustering.h).
#include "dh_vlm/perception/clustering.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>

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

// floor(v) as an integer, without the libm call (three per input point of the voxel grid):
// truncation, one down for negative non-integers; std::floor where truncation could overflow.
std::int64_t floorIndex(float v)
{
  if (!(std::abs(v) < 4.0e18f))
  {
    return static_cast<std::int64_t>(std::floor(v));
  }
  const std::int64_t t = static_cast<std::int64_t>(v);
  return t - (v < static_cast<float>(t) ? 1 : 0);
}

}  // namespace

std::vector<Eigen::Vector3f> voxelDownsample(const std::vector<Eigen::Vector3f>& points, double leaf)
{
  std::vector<Eigen::Vector3f> out;
  if (!(leaf > 0.0))
  {
    for (const Eigen::Vector3f& p : points)
    {
      if (p.allFinite())
      {
        out.push_back(p);
      }
    }
    return out;
  }
  const float inv = static_cast<float>(1.0 / leaf);
  // Voxel indices as PCL computes them (floor(p * 1/leaf)), then relative to their minimum.
  struct Cell
  {
    std::int64_t x, y, z;
  };
  std::vector<Cell> cells;
  std::vector<int> source;
  cells.reserve(points.size());
  source.reserve(points.size());
  std::int64_t x0 = std::numeric_limits<std::int64_t>::max(), y0 = x0, x1 = std::numeric_limits<std::int64_t>::min(),
               y1 = x1;
  for (std::size_t i = 0; i < points.size(); ++i)
  {
    const Eigen::Vector3f& p = points[i];
    if (!p.allFinite())
    {
      continue;
    }
    const Cell c{floorIndex(p.x() * inv), floorIndex(p.y() * inv), floorIndex(p.z() * inv)};
    x0 = std::min(x0, c.x);
    x1 = std::max(x1, c.x);
    y0 = std::min(y0, c.y);
    y1 = std::max(y1, c.y);
    cells.push_back(c);
    source.push_back(static_cast<int>(i));
  }
  if (cells.empty())
  {
    return out;
  }
  const std::int64_t nx = x1 - x0 + 1, ny = y1 - y0 + 1;
  std::vector<int> order(cells.size());
  if (nx * ny <= (std::int64_t(1) << 23))
  {
    // Counting sort by BEV column (x index major, y minor).
    std::vector<int> start(static_cast<std::size_t>(nx * ny) + 1, 0);
    std::vector<int> column(cells.size());
    for (std::size_t k = 0; k < cells.size(); ++k)
    {
      column[k] = static_cast<int>((cells[k].x - x0) * ny + (cells[k].y - y0));
      ++start[column[k] + 1];
    }
    for (std::size_t c = 1; c < start.size(); ++c)
    {
      start[c] += start[c - 1];
    }
    for (std::size_t k = 0; k < cells.size(); ++k)
    {
      order[start[column[k]]++] = static_cast<int>(k);
    }
  }
  else
  {
    for (std::size_t k = 0; k < order.size(); ++k)
    {
      order[k] = static_cast<int>(k);
    }
    std::sort(order.begin(), order.end(),
              [&](int a, int b)
              { return cells[a].x != cells[b].x ? cells[a].x < cells[b].x : cells[a].y < cells[b].y; });
  }
  // Within a column: by z index (columns hold few points), then one centroid per run.
  std::size_t begin = 0;
  while (begin < order.size())
  {
    std::size_t end = begin + 1;
    while (end < order.size() && cells[order[end]].x == cells[order[begin]].x &&
           cells[order[end]].y == cells[order[begin]].y)
    {
      ++end;
    }
    // Insertion sort: stable, no allocation (std::stable_sort's buffer per column cost more
    // than the rest of the grid), and columns hold a handful of points.
    for (std::size_t m = begin + 1; m < end; ++m)
    {
      const int key = order[m];
      std::size_t j = m;
      while (j > begin && cells[order[j - 1]].z > cells[key].z)
      {
        order[j] = order[j - 1];
        --j;
      }
      order[j] = key;
    }
    std::size_t k = begin;
    while (k < end)
    {
      std::size_t run = k + 1;
      while (run < end && cells[order[run]].z == cells[order[k]].z)
      {
        ++run;
      }
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (std::size_t m = k; m < run; ++m)
      {
        sum += points[source[order[m]]].cast<double>();
      }
      out.push_back((sum / static_cast<double>(run - k)).cast<float>());
      k = run;
    }
    begin = end;
  }
  return out;
}

std::vector<Eigen::Vector3f> voxelDownsampleReference(const std::vector<Eigen::Vector3f>& points, double leaf)
{
  std::vector<Eigen::Vector3f> out;
  if (!(leaf > 0.0))
  {
    for (const Eigen::Vector3f& p : points)
    {
      if (p.allFinite())
      {
        out.push_back(p);
      }
    }
    return out;
  }
  const float inv = static_cast<float>(1.0 / leaf);
  std::map<std::array<std::int64_t, 3>, std::pair<Eigen::Vector3d, int>> voxels;
  for (const Eigen::Vector3f& p : points)
  {
    if (!p.allFinite())
    {
      continue;
    }
    auto& v =
        voxels[{static_cast<std::int64_t>(std::floor(p.x() * inv)), static_cast<std::int64_t>(std::floor(p.y() * inv)),
                static_cast<std::int64_t>(std::floor(p.z() * inv))}];
    if (v.second == 0)
    {
      v.first.setZero();
    }
    v.first += p.cast<double>();
    ++v.second;
  }
  for (const auto& kv : voxels)
  {
    out.push_back((kv.second.first / kv.second.second).cast<float>());
  }
  return out;
}

std::vector<std::vector<int>> euclideanClusters(const std::vector<Eigen::Vector3f>& points,
                                                const ClusteringConfig& config)
{
  const float tol = static_cast<float>(std::max(config.tolerance, 1e-3));
  const float per_metre = static_cast<float>(std::max(config.tolerance_per_metre, 0.0));
  // Per-point tolerance (squared) and reach: a point j links to i when |p_j - p_i| <= max(t_i,
  // t_j), and t_j <= per_metre (r_i + |p_j - p_i|), so every partner of i lies within
  // reach_i = max(t_i, per_metre r_i / (1 - per_metre)) of it (unbounded from a metre per metre).
  std::vector<float> tol2_of(points.size(), tol * tol);
  std::vector<float> reach_of(points.size(), tol);
  if (per_metre > 0.0f)
  {
    for (std::size_t i = 0; i < points.size(); ++i)
    {
      if (points[i].allFinite())
      {
        const float r = points[i].head<2>().norm();
        const float t = std::max(tol, per_metre * r);
        tol2_of[i] = t * t;
        reach_of[i] = per_metre < 0.999f ? std::max(t, per_metre * r / (1.0f - per_metre))
                                         : std::numeric_limits<float>::infinity();
      }
    }
  }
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
  // Columns as wide as the base tolerance; a point whose reach is wider (far from the sensor)
  // searches as many columns each way as its reach spans. (Columns as wide as the largest
  // tolerance, 2 m at 140 m, put ~40 m^2 of a near wall into every near point's search.) A huge
  // extent gets wider columns: still correct, only slower.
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
      // Columns within the reach: the point lies inside its own column, so k columns each way
      // cover every partner within k * cell along each axis.
      const double span = std::ceil(reach_of[i] / cell);
      const int k = span < nx + ny ? std::max(1, static_cast<int>(span)) : nx + ny;
      for (int ax = std::max(cx - k, 0); ax <= std::min(cx + k, nx - 1); ++ax)
      {
        const int row = ax * ny;
        const int first = start[row + std::max(cy - k, 0)];
        const int last = start[row + std::min(cy + k, ny - 1) + 1];
        // Columns of one x index are consecutive in `order`: one run per x.
        for (int m = first; m < last; ++m)
        {
          const int j = order[m];
          if (!visited[j] && (points[j] - p).squaredNorm() <= std::max(tol2_of[i], tol2_of[j]))
          {
            visited[j] = 1;
            queue.push_back(j);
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
  const float per_metre = static_cast<float>(std::max(config.tolerance_per_metre, 0.0));
  auto tol2 = [&](std::size_t i)
  {
    const float t = std::max(tol, per_metre * points[i].head<2>().norm());
    return t * t;
  };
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
        if (!visited[j] && points[j].allFinite() &&
            (points[j] - points[queue[head]]).squaredNorm() <= std::max(tol2(j), tol2(queue[head])))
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
