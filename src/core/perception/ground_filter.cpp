// Plane fit for the ground under the sensor, then a polar scan with slope limits (ground_filter.h).
#include "dh_vlm/perception/ground_filter.h"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

namespace dh_vlm
{
namespace perception
{
namespace
{
constexpr double kDegToRad = M_PI / 180.0;

// Small deterministic generator: the same cloud gives the same ground on every run.
struct SplitMix
{
  std::uint64_t s;
  std::uint64_t next()
  {
    std::uint64_t z = (s += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
};

bool planeThrough(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, Eigen::Vector3d* out)
{
  Eigen::Matrix3d m;
  m << 1, a.x(), a.y(), 1, b.x(), b.y(), 1, c.x(), c.y();
  const double det = m.determinant();
  if (std::abs(det) < 1e-6)
  {
    return false;
  }
  *out = m.inverse() * Eigen::Vector3d(a.z(), b.z(), c.z());
  return true;
}

}  // namespace

double GroundModel::heightAt(double x, double y) const
{
  if (!valid || rays_.empty())
  {
    return planeHeightAt(x, y);
  }
  const double az = std::atan2(y, x) + M_PI;
  const int ray = std::min(static_cast<int>(az / ray_angle_), static_cast<int>(rays_.size()) - 1);
  const RayGround& g = rays_[ray];
  const float r = static_cast<float>(std::hypot(x, y));
  if (g.range.empty())
  {
    return planeHeightAt(x, y);
  }
  // Between two ground cells of the ray (an object usually stands between them): linear
  // interpolation; beyond the last one: its height.
  const std::size_t k = static_cast<std::size_t>(std::upper_bound(g.range.begin(), g.range.end(), r) - g.range.begin());
  if (k == 0)
  {
    return g.height.front();
  }
  if (k == g.range.size())
  {
    return g.height.back();
  }
  const float span = g.range[k] - g.range[k - 1];
  const float t = span > 0.0f ? (r - g.range[k - 1]) / span : 0.0f;
  return g.height[k - 1] + t * (g.height[k] - g.height[k - 1]);
}

GroundFilter::GroundFilter(const GroundFilterConfig& config) : config_(config) {}

namespace
{
// The lowest point of each fit cell within the fit radius (the first one of equal height), and
// the lowest finite point of all. The plain definition: a hash map keyed by cell.
std::vector<Eigen::Vector3d> lowestCellsReference(const std::vector<Eigen::Vector3f>& points,
                                                  const GroundFilterConfig& config, double* global_min)
{
  std::unordered_map<std::int64_t, Eigen::Vector3d> lowest;
  const double cell = config.fit_cell_size;
  for (const Eigen::Vector3f& p : points)
  {
    if (!p.allFinite())
    {
      continue;
    }
    *global_min = std::min(*global_min, static_cast<double>(p.z()));
    if (std::hypot(p.x(), p.y()) > config.fit_radius)
    {
      continue;
    }
    const std::int64_t key = (static_cast<std::int64_t>(std::floor(p.x() / cell)) << 32) ^
                             (static_cast<std::int64_t>(std::floor(p.y() / cell)) & 0xffffffff);
    auto it = lowest.find(key);
    if (it == lowest.end() || p.z() < it->second.z())
    {
      lowest[key] = p.cast<double>();
    }
  }
  std::vector<Eigen::Vector3d> cells;
  cells.reserve(lowest.size());
  for (const auto& kv : lowest)
  {
    cells.push_back(kv.second);
  }
  return cells;
}

// The same on a dense grid over the fit disc (the hash map's lookups were a third of the
// filter); the hash map where the grid would be huge.
std::vector<Eigen::Vector3d> lowestCells(const std::vector<Eigen::Vector3f>& points, const GroundFilterConfig& config,
                                         double* global_min)
{
  const double cell = config.fit_cell_size;
  const double half_cells = std::ceil(std::max(config.fit_radius, 0.0) / cell) + 1;
  if (!(cell > 0.0) || !(half_cells <= 1024))
  {
    return lowestCellsReference(points, config, global_min);
  }
  const std::int64_t half = static_cast<std::int64_t>(half_cells);
  const std::int64_t side = 2 * half + 1;
  std::vector<int> lowest(static_cast<std::size_t>(side * side), -1);
  std::vector<int> used;
  for (std::size_t i = 0; i < points.size(); ++i)
  {
    const Eigen::Vector3f& p = points[i];
    if (!p.allFinite())
    {
      continue;
    }
    *global_min = std::min(*global_min, static_cast<double>(p.z()));
    if (std::hypot(p.x(), p.y()) > config.fit_radius)
    {
      continue;
    }
    const std::int64_t ix = static_cast<std::int64_t>(std::floor(p.x() / cell)) + half;
    const std::int64_t iy = static_cast<std::int64_t>(std::floor(p.y() / cell)) + half;
    if (ix < 0 || iy < 0 || ix >= side || iy >= side)
    {
      continue;  // not reached: |x|, |y| <= fit_radius
    }
    int& slot = lowest[static_cast<std::size_t>(ix * side + iy)];
    if (slot < 0)
    {
      used.push_back(static_cast<int>(ix * side + iy));
      slot = static_cast<int>(i);
    }
    else if (p.z() < points[slot].z())
    {
      slot = static_cast<int>(i);
    }
  }
  std::vector<Eigen::Vector3d> cells;
  cells.reserve(used.size());
  for (const int u : used)
  {
    cells.push_back(points[lowest[u]].cast<double>());
  }
  return cells;
}

}  // namespace

GroundModel GroundFilter::fitPlane(const std::vector<Eigen::Vector3f>& points) const
{
  return fitPlane(points, false);
}

GroundModel GroundFilter::fitPlane(const std::vector<Eigen::Vector3f>& points, bool reference) const
{
  GroundModel model;
  double global_min = std::numeric_limits<double>::infinity();
  std::vector<Eigen::Vector3d> cells =
      reference ? lowestCellsReference(points, config_, &global_min) : lowestCells(points, config_, &global_min);
  if (!std::isfinite(global_min))
  {
    return model;  // no finite point
  }
  model.valid = true;
  // Hash order is not portable; sort so that sampling is reproducible.
  std::sort(cells.begin(), cells.end(),
            [](const Eigen::Vector3d& a, const Eigen::Vector3d& b)
            { return a.x() != b.x() ? a.x() < b.x() : a.y() < b.y(); });
  model.plane = Eigen::Vector3d(cells.empty() ? global_min : cells.front().z(), 0.0, 0.0);
  if (cells.size() < 3)
  {
    double zmin = global_min;
    for (const Eigen::Vector3d& c : cells)
    {
      zmin = std::min(zmin, c.z());
    }
    model.plane = Eigen::Vector3d(zmin, 0.0, 0.0);
    return model;
  }
  const double max_gradient = std::tan(config_.global_slope_deg * kDegToRad);
  const double tol = config_.non_ground_height;
  auto count_inliers = [&](const Eigen::Vector3d& pl)
  {
    int n = 0;
    for (const Eigen::Vector3d& c : cells)
    {
      n += std::abs(c.z() - (pl[0] + pl[1] * c.x() + pl[2] * c.y())) <= tol;
    }
    return n;
  };
  SplitMix rng{0x5eedULL + cells.size()};
  Eigen::Vector3d best = Eigen::Vector3d(global_min, 0.0, 0.0);
  int best_inliers = -1;
  for (int it = 0; it < config_.fit_iterations; ++it)
  {
    const std::size_t i = rng.next() % cells.size();
    const std::size_t j = rng.next() % cells.size();
    const std::size_t k = rng.next() % cells.size();
    Eigen::Vector3d pl;
    if (i == j || j == k || i == k || !planeThrough(cells[i], cells[j], cells[k], &pl) ||
        std::hypot(pl[1], pl[2]) > max_gradient)
    {
      continue;
    }
    const int n = count_inliers(pl);
    // Ties go to the lower plane: the road lies below roofs and the tops of walls.
    if (n > best_inliers || (n == best_inliers && pl[0] < best[0]))
    {
      best_inliers = n;
      best = pl;
    }
  }
  if (best_inliers < 0)
  {
    // Every sample degenerate (cells on one line): a level plane through their lowest point.
    double zmin = cells.front().z();
    for (const Eigen::Vector3d& c : cells)
    {
      zmin = std::min(zmin, c.z());
    }
    model.plane = Eigen::Vector3d(zmin, 0.0, 0.0);
    return model;
  }
  // Least-squares refinement on the inliers, kept only if it stays within the slope limit.
  Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
  Eigen::Vector3d atb = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3d& c : cells)
  {
    if (std::abs(c.z() - (best[0] + best[1] * c.x() + best[2] * c.y())) <= tol)
    {
      const Eigen::Vector3d row(1.0, c.x(), c.y());
      ata += row * row.transpose();
      atb += row * c.z();
    }
  }
  const Eigen::Vector3d refined = ata.ldlt().solve(atb);
  model.plane = refined.allFinite() && std::hypot(refined[1], refined[2]) <= max_gradient ? refined : best;
  return model;
}

std::vector<std::uint8_t> GroundFilter::segment(const std::vector<Eigen::Vector3f>& points,
                                                GroundModel* model_out) const
{
  return segment(points, model_out, false);
}

std::vector<std::uint8_t> GroundFilter::segmentReference(const std::vector<Eigen::Vector3f>& points,
                                                         GroundModel* model_out) const
{
  return segment(points, model_out, true);
}

std::vector<std::uint8_t> GroundFilter::segment(const std::vector<Eigen::Vector3f>& points, GroundModel* model_out,
                                                bool reference) const
{
  std::vector<std::uint8_t> is_ground(points.size(), 0);
  GroundModel model = fitPlane(points, reference);
  // At least 0.1 deg so that the ray index fits its 12 bits of the sort key.
  const double ray_angle = std::max(config_.ray_angle_deg, 0.1) * kDegToRad;
  const int num_rays = static_cast<int>(std::ceil(2.0 * M_PI / ray_angle));
  model.ray_angle_ = ray_angle;
  model.rays_.assign(num_rays, {});
  if (!model.valid)
  {
    if (model_out)
    {
      *model_out = model;
    }
    return is_ground;
  }
  // Sort points by (ray, radial cell) through one key per point.
  const double cell = std::max(config_.cell_size, 0.01);
  std::vector<std::uint64_t> keys;
  keys.reserve(points.size());
  std::uint64_t max_cell = 0;
  for (std::size_t i = 0; i < points.size(); ++i)
  {
    const Eigen::Vector3f& p = points[i];
    if (!p.allFinite() || i >= (1ULL << 26))
    {
      continue;
    }
    const double r = std::hypot(p.x(), p.y());
    const int ray = std::min(static_cast<int>((std::atan2(p.y(), p.x()) + M_PI) / ray_angle), num_rays - 1);
    const std::uint64_t c = std::min<std::uint64_t>(static_cast<std::uint64_t>(r / cell), (1ULL << 24) - 1);
    max_cell = std::max(max_cell, c);
    keys.push_back((static_cast<std::uint64_t>(ray) << 50) | (c << 26) | i);
  }
  const std::uint64_t buckets = static_cast<std::uint64_t>(num_rays) * (max_cell + 1);
  if (reference || buckets > (1ULL << 22))
  {
    std::sort(keys.begin(), keys.end());
  }
  else
  {
    // Counting sort by (ray, cell): the keys come in index order, so each bucket stays in index
    // order and the result equals the comparison sort's (a third of the filter's time went to
    // std::sort).
    std::vector<std::uint32_t> start(buckets + 1, 0);
    for (const std::uint64_t k : keys)
    {
      ++start[(k >> 50) * (max_cell + 1) + ((k >> 26) & ((1ULL << 24) - 1)) + 1];
    }
    for (std::size_t b = 1; b < start.size(); ++b)
    {
      start[b] += start[b - 1];
    }
    std::vector<std::uint64_t> sorted(keys.size());
    for (const std::uint64_t k : keys)
    {
      sorted[start[(k >> 50) * (max_cell + 1) + ((k >> 26) & ((1ULL << 24) - 1))]++] = k;
    }
    keys = std::move(sorted);
  }

  const double tan_global = std::tan(config_.global_slope_deg * kDegToRad);
  const double tan_local = std::tan(config_.local_slope_deg * kDegToRad);
  const double h = config_.non_ground_height;
  const double z0 = model.planeHeightAt(0.0, 0.0);
  const std::uint64_t index_mask = (1ULL << 26) - 1;
  std::size_t begin = 0;
  int current_ray = -1;
  double ref_r = 0.0;
  double ref_z = z0;
  while (begin < keys.size())
  {
    const std::uint64_t cell_key = keys[begin] >> 26;
    std::size_t end = begin;
    double zmin = std::numeric_limits<double>::infinity();
    double r_at_min = 0.0;
    while (end < keys.size() && (keys[end] >> 26) == cell_key)
    {
      const Eigen::Vector3f& p = points[keys[end] & index_mask];
      if (p.z() < zmin)
      {
        zmin = p.z();
        r_at_min = std::hypot(p.x(), p.y());
      }
      ++end;
    }
    const int ray = static_cast<int>(cell_key >> 24);
    if (ray != current_ray)
    {
      current_ray = ray;
      ref_r = 0.0;
      ref_z = z0;
    }
    const bool global_ok = std::abs(zmin - z0) <= std::max(h, r_at_min * tan_global);
    const bool local_ok = std::abs(zmin - ref_z) <= std::max(h, (r_at_min - ref_r) * tan_local);
    if (global_ok && local_ok)
    {
      for (std::size_t k = begin; k < end; ++k)
      {
        const std::size_t i = keys[k] & index_mask;
        is_ground[i] = points[i].z() <= zmin + h;
      }
      ref_r = r_at_min;
      ref_z = zmin;
      model.rays_[ray].range.push_back(static_cast<float>(r_at_min));
      model.rays_[ray].height.push_back(static_cast<float>(zmin));
    }
    begin = end;
  }
  // Ranges within a ray were pushed in cell order; points in one cell can put r_at_min slightly
  // out of order, which heightAt's binary search must not see.
  for (GroundModel::RayGround& g : model.rays_)
  {
    for (std::size_t k = 1; k < g.range.size(); ++k)
    {
      g.range[k] = std::max(g.range[k], g.range[k - 1]);
    }
  }
  if (model_out)
  {
    *model_out = std::move(model);
  }
  return is_ground;
}

}  // namespace perception
}  // namespace dh_vlm
