// Ground removal and grid Euclidean clustering of one sweep (cloud_clusters.h).
#include "dh_vlm/data/cloud_clusters.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <numeric>
#include <unordered_map>

namespace dh_vlm
{
namespace data
{
namespace
{
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

std::int64_t cellKey(std::int64_t i, std::int64_t j, std::int64_t k = 0)
{
  // 21 bits per axis: +-1e6 cells, far beyond any LiDAR's range at the cell sizes used.
  constexpr std::int64_t kOff = 1 << 20;
  return ((i + kOff) << 42) | ((j + kOff) << 21) | (k + kOff);
}

// Dominant ground height: the most populated 0.1 m z bin among the points below the sensor.
double dominantGround(const PointCloud& cloud, double max_range)
{
  std::map<long, int> bins;
  for (const auto& p : cloud.points)
  {
    if (p.z() < 0.0f && std::hypot(p.x(), p.y()) <= max_range)
    {
      ++bins[static_cast<long>(std::floor(p.z() / 0.1))];
    }
  }
  if (bins.empty())
  {
    return std::numeric_limits<double>::quiet_NaN();
  }
  auto best = bins.begin();
  for (auto it = bins.begin(); it != bins.end(); ++it)
  {
    if (it->second > best->second)
    {
      best = it;
    }
  }
  return (static_cast<double>(best->first) + 0.5) * 0.1;
}

int findRoot(std::vector<int>& parent, int x)
{
  while (parent[x] != x)
  {
    parent[x] = parent[parent[x]];
    x = parent[x];
  }
  return x;
}

std::vector<std::vector<int>> groupsOf(std::vector<int>& parent)
{
  const int n = static_cast<int>(parent.size());
  std::vector<int> label(n, -1);
  std::vector<std::vector<int>> out;
  for (int i = 0; i < n; ++i)
  {
    const int r = findRoot(parent, i);
    if (label[r] < 0)
    {
      label[r] = static_cast<int>(out.size());
      out.emplace_back();
    }
    out[label[r]].push_back(i);
  }
  return out;
}
}  // namespace

std::vector<float> localGround(const PointCloud& cloud, const ClusterParams& params)
{
  const std::size_t n = cloud.points.size();
  std::vector<float> ground(n, kNaN);
  const double dominant = dominantGround(cloud, params.max_range);
  if (!std::isfinite(dominant))
  {
    return ground;
  }
  const double floor_z = dominant - params.ground_noise;
  const double cap = dominant + params.ground_cap;
  std::unordered_map<std::int64_t, float> lowest;
  auto cellOf = [&](const Eigen::Vector3f& p)
  {
    return std::make_pair(static_cast<std::int64_t>(std::floor(p.x() / params.ground_cell)),
                          static_cast<std::int64_t>(std::floor(p.y() / params.ground_cell)));
  };
  auto usable = [&](const Eigen::Vector3f& p)
  { return p.allFinite() && p.z() >= floor_z && std::hypot(p.x(), p.y()) <= params.max_range; };
  for (const auto& p : cloud.points)
  {
    if (!usable(p))
    {
      continue;
    }
    const auto [i, j] = cellOf(p);
    auto it = lowest.find(cellKey(i, j));
    if (it == lowest.end())
    {
      lowest.emplace(cellKey(i, j), p.z());
    }
    else
    {
      it->second = std::min(it->second, p.z());
    }
  }
  // The window minimum per occupied cell, computed once per cell.
  std::unordered_map<std::int64_t, float> window;
  const int w = params.ground_window;
  for (std::size_t k = 0; k < n; ++k)
  {
    const auto& p = cloud.points[k];
    if (!usable(p))
    {
      continue;
    }
    const auto [i, j] = cellOf(p);
    const std::int64_t key = cellKey(i, j);
    auto it = window.find(key);
    if (it == window.end())
    {
      float m = std::numeric_limits<float>::max();
      for (int di = -w; di <= w; ++di)
      {
        for (int dj = -w; dj <= w; ++dj)
        {
          const auto c = lowest.find(cellKey(i + di, j + dj));
          if (c != lowest.end())
          {
            m = std::min(m, c->second);
          }
        }
      }
      it = window.emplace(key, static_cast<float>(std::min<double>(m, cap))).first;
    }
    ground[k] = it->second;
  }
  return ground;
}

std::vector<std::vector<int>> euclideanClusters(const std::vector<Eigen::Vector3f>& points, double tolerance)
{
  const int n = static_cast<int>(points.size());
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  std::unordered_map<std::int64_t, std::vector<int>> cells;
  cells.reserve(points.size());
  std::vector<std::int64_t> ci(n), cj(n), ck(n);
  for (int a = 0; a < n; ++a)
  {
    ci[a] = static_cast<std::int64_t>(std::floor(points[a].x() / tolerance));
    cj[a] = static_cast<std::int64_t>(std::floor(points[a].y() / tolerance));
    ck[a] = static_cast<std::int64_t>(std::floor(points[a].z() / tolerance));
    cells[cellKey(ci[a], cj[a], ck[a])].push_back(a);
  }
  const float tol2 = static_cast<float>(tolerance * tolerance);
  for (int a = 0; a < n; ++a)
  {
    // Cells of side `tolerance`: every partner lies in the 27 cells around a's.
    for (int di = -1; di <= 1; ++di)
    {
      for (int dj = -1; dj <= 1; ++dj)
      {
        for (int dk = -1; dk <= 1; ++dk)
        {
          const auto it = cells.find(cellKey(ci[a] + di, cj[a] + dj, ck[a] + dk));
          if (it == cells.end())
          {
            continue;
          }
          for (int b : it->second)
          {
            if (b > a && (points[a] - points[b]).squaredNorm() <= tol2)
            {
              const int ra = findRoot(parent, a);
              const int rb = findRoot(parent, b);
              if (ra != rb)
              {
                parent[std::max(ra, rb)] = std::min(ra, rb);
              }
            }
          }
        }
      }
    }
  }
  return groupsOf(parent);
}

std::vector<std::vector<int>> euclideanClustersPlain(const std::vector<Eigen::Vector3f>& points, double tolerance)
{
  const int n = static_cast<int>(points.size());
  std::vector<bool> seen(n, false);
  std::vector<std::vector<int>> out;
  const float tol2 = static_cast<float>(tolerance * tolerance);
  for (int s = 0; s < n; ++s)
  {
    if (seen[s])
    {
      continue;
    }
    std::vector<int> group = {s};
    seen[s] = true;
    for (std::size_t q = 0; q < group.size(); ++q)
    {
      for (int b = 0; b < n; ++b)
      {
        if (!seen[b] && (points[group[q]] - points[b]).squaredNorm() <= tol2)
        {
          seen[b] = true;
          group.push_back(b);
        }
      }
    }
    std::sort(group.begin(), group.end());
    out.push_back(group);
  }
  return out;
}

std::vector<PointCluster> clusterCloud(const PointCloud& cloud, const ClusterParams& params)
{
  const std::vector<float> ground = localGround(cloud, params);
  std::vector<Eigen::Vector3f> above;
  std::vector<int> index;
  for (std::size_t k = 0; k < cloud.points.size(); ++k)
  {
    if (std::isfinite(ground[k]) && cloud.points[k].z() > ground[k] + params.ground_clearance)
    {
      above.push_back(cloud.points[k]);
      index.push_back(static_cast<int>(k));
    }
  }
  std::vector<PointCluster> out;
  for (const auto& group : euclideanClusters(above, params.tolerance))
  {
    if (static_cast<int>(group.size()) < params.min_points)
    {
      continue;
    }
    PointCluster c;
    c.min = Eigen::Vector3f::Constant(std::numeric_limits<float>::max());
    c.max = -c.min;
    double extent_min[8];
    double extent_max[8];
    std::fill(extent_min, extent_min + 8, std::numeric_limits<double>::max());
    std::fill(extent_max, extent_max + 8, -std::numeric_limits<double>::max());
    for (int g : group)
    {
      const Eigen::Vector3f& p = above[g];
      const int k = index[g];
      c.indices.push_back(k);
      c.min = c.min.cwiseMin(p);
      c.max = c.max.cwiseMax(p);
      c.height = std::max(c.height, static_cast<double>(p.z() - ground[k]));
      for (int d = 0; d < 8; ++d)
      {
        const double a = d * M_PI / 8.0;
        const double v = std::cos(a) * p.x() + std::sin(a) * p.y();
        extent_min[d] = std::min(extent_min[d], v);
        extent_max[d] = std::max(extent_max[d], v);
      }
    }
    for (int d = 0; d < 8; ++d)
    {
      c.footprint = std::max(c.footprint, extent_max[d] - extent_min[d]);
    }
    out.push_back(std::move(c));
  }
  return out;
}

int footprintClass(double footprint)
{
  return footprint < 0.5 ? 0 : (footprint < 2.0 ? 1 : (footprint < 6.0 ? 2 : 3));
}

int heightBand(double height)
{
  return height < 1.0 ? 0 : (height < 2.5 ? 1 : (height < 5.0 ? 2 : 3));
}

}  // namespace data
}  // namespace dh_vlm
