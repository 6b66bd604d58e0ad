// Street clutter: item shapes as upright boxes and their placement on the sidewalks (clutter.h).
#include "dh_vlm/sim/clutter.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/sim/scenario.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>

namespace dh_vlm
{
namespace sim
{
namespace
{
Eigen::Vector2d leftOf(const Eigen::Vector2d& d)
{
  return Eigen::Vector2d(-d.y(), d.x());
}

// Free / taken cells of the ground plane in the scene's local frame. A rectangle is free when
// no taken cell centre lies within `margin` of it and it lies inside the grid.
class Grid
{
public:
  Grid(double half_extent, double cell)
      : half_(half_extent), cell_(cell), n_(static_cast<int>(std::ceil(2.0 * half_extent / cell)))
  {
    taken_.assign(static_cast<std::size_t>(n_) * n_, 0);
  }

  void mark(const Rect2& r, double margin)
  {
    visit(
        r, margin,
        [this](std::size_t idx)
        {
          taken_[idx] = 1;
          return true;
        },
        false);
  }

  bool free(const Rect2& r, double margin) const
  {
    return visit(
        r, margin, [this](std::size_t idx) { return taken_[idx] == 0; }, true);
  }

private:
  // Calls f on every cell whose centre lies within margin of r; stops at the first false.
  // With outside_fails, a rectangle reaching beyond the grid counts as not free.
  bool visit(const Rect2& r, double margin, const std::function<bool(std::size_t)>& f, bool outside_fails) const
  {
    const double reach = 0.5 * std::hypot(r.l, r.w) + margin;
    const int i0 = static_cast<int>(std::floor((r.center.x() - reach + half_) / cell_));
    const int i1 = static_cast<int>(std::floor((r.center.x() + reach + half_) / cell_));
    const int j0 = static_cast<int>(std::floor((r.center.y() - reach + half_) / cell_));
    const int j1 = static_cast<int>(std::floor((r.center.y() + reach + half_) / cell_));
    if (outside_fails && (i0 < 0 || j0 < 0 || i1 >= n_ || j1 >= n_))
    {
      return false;
    }
    for (int i = std::max(0, i0); i <= std::min(n_ - 1, i1); ++i)
    {
      for (int j = std::max(0, j0); j <= std::min(n_ - 1, j1); ++j)
      {
        const Eigen::Vector2d c((i + 0.5) * cell_ - half_, (j + 0.5) * cell_ - half_);
        if (pointRectDistance(c, r) <= margin && !f(static_cast<std::size_t>(i) * n_ + j))
        {
          return false;
        }
      }
    }
    return true;
  }

  double half_;
  double cell_;
  int n_;
  std::vector<unsigned char> taken_;
};

// One upright box: footprint centre, yaw, along/across sizes, bottom height and height.
Occluder box(const Eigen::Vector2d& c, double yaw, double l, double w, double z0, double h, double reflectivity,
             OccluderKind kind, double porosity = 0.0)
{
  Occluder o;
  o.box.center = Eigen::Vector3d(c.x(), c.y(), z0 + h / 2.0);
  o.box.l = l;
  o.box.w = w;
  o.box.h = h;
  o.box.yaw = yaw;
  o.reflectivity = static_cast<float>(reflectivity);
  o.porosity = static_cast<float>(porosity);
  // Porous vegetation is foliage: its returns come from inside it.
  o.scatter = kind == OccluderKind::kVegetation && porosity > 0.0 ? 1.0f : 0.0f;
  o.kind = kind;
  return o;
}

// A roadside of one arm: positions by distance from the centre (along) and offset behind the
// kerb line (o, towards the buildings).
struct Roadside
{
  Eigen::Vector2d d;    // along the arm, outwards
  Eigen::Vector2d out;  // across, away from the road
  double kerb = 0.0;    // lateral distance of the kerb line from the arm's axis
  double yaw = 0.0;     // of the road direction

  Eigen::Vector2d at(double along, double o) const
  {
    return d * along + out * (kerb + o);
  }
  Rect2 rect(double along, double o, double along_size, double across_size) const
  {
    return Rect2{at(along, o), yaw, along_size, across_size};
  }
};

class Placer
{
public:
  Placer(Scenario& sc, const ClutterConfig& config, std::uint64_t seed)
      : sc_(sc), world_(*sc.world), c_(config), rng_(seed), grid_(config.length + 40.0, 0.25)
  {
    summary_.items.assign(static_cast<int>(OccluderKind::kCount), 0);
  }

  ClutterSummary run()
  {
    markLanesAndAgents();
    // Traffic-light poles stand at the junction corners, before the square is closed.
    for (int arm = 0; arm < 4; ++arm)
    {
      const bool want = rng_.chance(c_.traffic_light_chance);
      const double along = world_.crosswalkFar() + rng_.uniform(0.8, 2.0);
      const double o = rng_.uniform(0.6, 1.2);
      if (want)
      {
        trafficLight(roadside(arm, 1.0), along, o);
      }
    }
    const double sq = world_.crosswalkFar() + c_.corner_clearance;
    grid_.mark(Rect2{Eigen::Vector2d::Zero(), 0.0, 2.0 * sq, 2.0 * sq}, 0.0);
    for (int arm = 0; arm < 4; ++arm)
    {
      for (const double side : {1.0, -1.0})
      {
        furnish(roadside(arm, side));
      }
    }
    world_.addOccluders(placed_);
    summary_.boxes = static_cast<int>(placed_.size());
    return summary_;
  }

private:
  Roadside roadside(int arm, double side) const
  {
    Roadside r;
    r.d = Intersection::armDirection(arm);
    r.out = leftOf(r.d) * side;
    r.kerb = world_.halfWidth();
    r.yaw = std::atan2(r.d.y(), r.d.x());
    return r;
  }

  // Lane areas of the HD map (centre lines + half a lane + margin), every agent's footprint
  // along its whole path (pedestrians' walk lines reach onto the sidewalks), the existing
  // occluders' footprints.
  void markLanesAndAgents()
  {
    const data::HdMap map = world_.toHdMap("clutter", Eigen::Isometry2d::Identity());
    const double half = world_.config().lane_width / 2.0 + c_.lane_margin;
    for (const auto& lane : map.lanes)
    {
      for (std::size_t i = 0; i + 1 < lane.centerline.size(); ++i)
      {
        const Eigen::Vector2d a = lane.centerline[i];
        const Eigen::Vector2d b = lane.centerline[i + 1];
        const Eigen::Vector2d m = 0.5 * (a + b);
        grid_.mark(Rect2{m, std::atan2(b.y() - a.y(), b.x() - a.x()), (b - a).norm(), 2.0 * half}, 0.0);
      }
    }
    for (const auto& a : sc_.traffic->agents())
    {
      if (a.stalled || a.path.empty())
      {
        const Eigen::Vector2d c = a.path.pointAt(a.s);
        grid_.mark(Rect2{c, a.path.headingAt(a.s), a.l, a.w}, 0.5);
        continue;
      }
      // 1 m steps: with the 0.5 m margin consecutive footprints overlap even for pedestrians.
      for (double s = 0.0; s <= a.path.length(); s += 1.0)
      {
        grid_.mark(Rect2{a.path.pointAt(s), a.path.headingAt(s), a.l, a.w}, 0.5);
      }
    }
    for (const auto& o : world_.occluders())
    {
      const Rect2 r{o.box.center.head<2>(), o.box.yaw, o.box.l, o.box.w};
      grid_.mark(r, 0.3);
      if (o.box.h >= 4.0 && o.box.l * o.box.w >= 30.0)
      {
        buildings_.push_back(r);
      }
    }
  }

  // Tries the footprint at the drawn place, then a little further along and out; takes the
  // first free one. Returns false (nothing placed) when none is free.
  bool claim(const Roadside& rs, double& along, double& o, double along_size, double across_size, double yaw_offset,
             double margin = 0.2)
  {
    const double shifts[4][2] = {{0.0, 0.0}, {0.0, 0.6}, {1.2, 0.0}, {-1.2, 0.3}};
    for (const auto& s : shifts)
    {
      const double u = along + s[0];
      const double v = o + s[1];
      if (u < 0.0 || u + along_size / 2.0 > c_.length)
      {
        continue;
      }
      Rect2 r = rs.rect(u, v, along_size, across_size);
      r.yaw += yaw_offset;
      if (grid_.free(r, margin))
      {
        grid_.mark(r, margin);
        along = u;
        o = v;
        return true;
      }
    }
    return false;
  }

  void add(const std::vector<Occluder>& boxes, OccluderKind kind)
  {
    placed_.insert(placed_.end(), boxes.begin(), boxes.end());
    ++summary_.items[static_cast<int>(kind)];
  }

  // Walks one roadside from the junction square outwards, one item every spacing * U(0.5, 1.5).
  void stroll(double spacing, const std::function<void(double)>& item)
  {
    if (spacing <= 0.0)
    {
      return;
    }
    const double start = world_.crosswalkFar() + c_.corner_clearance;
    for (double along = start + spacing * rng_.uniform(0.0, 1.0); along < c_.length;
         along += spacing * rng_.uniform(0.5, 1.5))
    {
      item(along);
    }
  }

  void furnish(const Roadside& rs)
  {
    if (c_.facades)
    {
      facades(rs);
    }
    if (rng_.chance(c_.fence_chance))
    {
      fence(rs, rng_.uniform(3.5, 6.5), false);
    }
    if (rng_.chance(c_.guard_rail_chance))
    {
      fence(rs, 0.35, true);
    }
    if (rng_.chance(c_.hedge_chance))
    {
      hedge(rs);
    }
    stroll(c_.light_spacing, [&](double u) { streetLight(rs, u); });
    stroll(c_.sign_spacing, [&](double u) { signPost(rs, u); });
    stroll(c_.tree_spacing, [&](double u) { tree(rs, u); });
    stroll(c_.bush_spacing, [&](double u) { bush(rs, u); });
    stroll(c_.shrub_bed_spacing, [&](double u) { shrubBed(rs, u); });
    stroll(c_.furniture_spacing, [&](double u) { furniture(rs, u); });
    stroll(c_.bollard_spacing, [&](double u) { bollards(rs, u); });
    stroll(c_.bike_row_spacing, [&](double u) { bikeRow(rs, u); });
  }

  // Facades wherever no building stands between 5 and 25 m behind the kerb.
  void facades(const Roadside& rs)
  {
    const double start = world_.crosswalkFar() + c_.corner_clearance;
    for (double along = start + rng_.uniform(0.0, 6.0); along < c_.length;)
    {
      const double len = rng_.uniform(10.0, 30.0);
      const double depth = rng_.uniform(6.0, 14.0);
      const double h = rng_.uniform(3.5, 18.0);
      double o = rng_.uniform(7.0, 11.0);
      const double refl = rng_.uniform(0.15, 0.45);
      const bool awning = rng_.chance(0.35);
      const double awning_z = rng_.uniform(2.6, 3.2);
      const double gap = rng_.uniform(2.0, 10.0);
      double u = along + len / 2.0;
      const Rect2 band = rs.rect(u, 15.0, len, 20.0);
      const bool built =
          std::any_of(buildings_.begin(), buildings_.end(), [&](const Rect2& b) { return rectsOverlap(b, band); });
      if (!built && claim(rs, u, o, len, 1.0, 0.0, 0.3))
      {
        // The claimed strip is the front; the block itself reaches back `depth`.
        std::vector<Occluder> b = {
            box(rs.at(u, o + depth / 2.0 - 0.5), rs.yaw, len, depth, 0.0, h, refl, OccluderKind::kFacade)};
        if (awning && o > 2.5)
        {
          b.push_back(box(rs.at(u, o - 1.25), rs.yaw, 0.9 * len, 1.5, awning_z, 0.15, refl, OccluderKind::kFacade));
        }
        add(b, OccluderKind::kFacade);
      }
      along += len + gap;
    }
  }

  // A fenced stretch: segments of posts with mesh panels or two rails, gaps between segments.
  // guard: a low guard rail along the kerb instead.
  void fence(const Roadside& rs, double o, bool guard)
  {
    const double start = world_.crosswalkFar() + c_.corner_clearance;
    const double stretch_start = start + rng_.uniform(0.0, 20.0);
    const double stretch_len = rng_.uniform(30.0, 90.0);
    const bool mesh = !guard && rng_.chance(0.5);
    const double h = guard ? rng_.uniform(0.7, 0.85) : rng_.uniform(1.0, 2.0);
    const double refl = rng_.uniform(0.2, 0.45);
    const double post = guard ? 2.0 : c_.post_spacing;
    for (double along = stretch_start; along < std::min(c_.length, stretch_start + stretch_len);)
    {
      const double len = rng_.uniform(6.0, 30.0);
      const double gap = rng_.uniform(2.0, 8.0);
      double u = along + len / 2.0;
      double v = o;
      if (post > 0.0 && claim(rs, u, v, len, 0.3, 0.0, 0.1))
      {
        std::vector<Occluder> b;
        const int n = std::max(1, static_cast<int>(std::round(len / post)));
        for (int k = 0; k <= n; ++k)
        {
          const double pu = u - len / 2.0 + len * k / n;
          b.push_back(box(rs.at(pu, v), rs.yaw, 0.08, 0.08, 0.0, h, refl, OccluderKind::kFence));
        }
        if (guard)
        {
          b.push_back(box(rs.at(u, v), rs.yaw, len, 0.05, h - 0.3, 0.3, refl + 0.1, OccluderKind::kFence));
        }
        else if (mesh)
        {
          b.push_back(
              box(rs.at(u, v), rs.yaw, len, 0.04, 0.05, h - 0.1, refl, OccluderKind::kFence, rng_.uniform(0.55, 0.8)));
        }
        else
        {
          for (const double z : {0.4 * h, 0.9 * h})
          {
            b.push_back(box(rs.at(u, v), rs.yaw, len, 0.05, z - 0.03, 0.06, refl, OccluderKind::kFence));
          }
        }
        add(b, OccluderKind::kFence);
      }
      along += len + gap;
    }
  }

  void hedge(const Roadside& rs)
  {
    const double start = world_.crosswalkFar() + c_.corner_clearance;
    const double stretch_start = start + rng_.uniform(0.0, 30.0);
    const double stretch_len = rng_.uniform(20.0, 60.0);
    const double o0 = rng_.uniform(1.0, 4.5);
    const double width = rng_.uniform(0.6, 1.2);
    const double h = rng_.uniform(0.6, 1.4);
    for (double along = stretch_start; along < std::min(c_.length, stretch_start + stretch_len);)
    {
      const double len = rng_.uniform(4.0, 20.0);
      const double gap = rng_.uniform(1.5, 5.0);
      double u = along + len / 2.0;
      double o = o0 + width / 2.0;
      if (claim(rs, u, o, len, width, 0.0))
      {
        add({box(rs.at(u, o), rs.yaw, len, width, 0.0, h, rng_.uniform(0.12, 0.25), OccluderKind::kVegetation, 0.15)},
            OccluderKind::kVegetation);
      }
      along += len + gap;
    }
  }

  // Traffic-light pole on the kerb of the incoming lanes, its arm over them at 5.6-6.4 m with one
  // signal head per lane hanging below.
  void trafficLight(const Roadside& rs, double along, double o)
  {
    const double h = rng_.uniform(6.0, 7.0);
    const double arm_z = rng_.uniform(5.6, 6.4);
    const double reach = rng_.uniform(0.6, 1.0) * rs.kerb + o;
    const double refl = rng_.uniform(0.3, 0.5);
    if (!claim(rs, along, o, 0.35, 0.35, 0.0, 0.3))
    {
      return;
    }
    std::vector<Occluder> b = {box(rs.at(along, o), rs.yaw, 0.3, 0.3, 0.0, h, refl, OccluderKind::kPole)};
    b.push_back(box(rs.at(along, o - reach / 2.0), rs.yaw, 0.2, reach, arm_z, 0.2, refl, OccluderKind::kPole));
    const double lw = world_.config().lane_width;
    for (int lane = 0; lane < world_.config().lanes; ++lane)
    {
      const double lo = -(lane + 0.5) * lw;
      if (-lo < reach - o)
      {
        b.push_back(box(rs.at(along, lo), rs.yaw, 0.4, 0.45, arm_z - 1.1, 1.1, 0.6, OccluderKind::kPole));
      }
    }
    add(b, OccluderKind::kPole);
  }

  void streetLight(const Roadside& rs, double along)
  {
    double o = rng_.uniform(0.4, 0.9);
    const double h = rng_.uniform(7.0, 11.0);
    const double d = rng_.uniform(0.18, 0.3);
    const double reach = rng_.uniform(1.5, 3.0);
    if (!claim(rs, along, o, d, d, 0.0, 0.3))
    {
      return;
    }
    add({box(rs.at(along, o), rs.yaw, d, d, 0.0, h, 0.4, OccluderKind::kPole),
         box(rs.at(along, o - reach / 2.0), rs.yaw, 0.12, reach, h - 0.3, 0.12, 0.4, OccluderKind::kPole),
         box(rs.at(along, o - reach), rs.yaw, 0.35, 0.7, h - 0.5, 0.25, 0.5, OccluderKind::kPole)},
        OccluderKind::kPole);
  }

  // One or two plates facing the traffic on a post; now and then a large sign on two posts.
  void signPost(const Roadside& rs, double along)
  {
    double o = rng_.uniform(0.3, 1.0);
    const bool large = rng_.chance(0.15);
    const double pw = large ? rng_.uniform(2.0, 4.0) : rng_.uniform(0.6, 1.2);
    const double ph = large ? rng_.uniform(1.5, 2.5) : rng_.uniform(0.5, 1.0);
    const double bottom = rng_.uniform(2.0, 2.8);
    const bool two = !large && rng_.chance(0.35);
    const double refl = rng_.uniform(0.75, 1.0);
    // o becomes the centre of the plate across the sidewalk.
    o += pw / 2.0;
    if (!claim(rs, along, o, 0.3, pw, 0.0, 0.2))
    {
      return;
    }
    const double oc = o;
    std::vector<Occluder> b;
    if (large)
    {
      for (const double s : {-0.4, 0.4})
      {
        b.push_back(box(rs.at(along, oc + s * pw), rs.yaw, 0.12, 0.12, 0.0, bottom + ph, 0.35, OccluderKind::kPole));
      }
    }
    else
    {
      b.push_back(box(rs.at(along, oc), rs.yaw, 0.09, 0.09, 0.0, bottom + ph, 0.35, OccluderKind::kPole));
    }
    b.push_back(box(rs.at(along, oc), rs.yaw, 0.04, pw, bottom, ph, refl, OccluderKind::kPole));
    if (two)
    {
      b.push_back(box(rs.at(along, oc), rs.yaw, 0.04, pw, bottom - ph - 0.1, ph, refl, OccluderKind::kPole));
    }
    add(b, OccluderKind::kPole);
  }

  // Trunk + crown of two or three porous boxes (round, conical, columnar or spreading). The
  // trunk is pruned to 2.5 m or more, so crowns stay above parked vans, and a crown never
  // reaches over the kerb.
  void tree(const Roadside& rs, double along)
  {
    const double height = rng_.uniform(c_.tree_height_min, c_.tree_height_max);
    const double width = rng_.uniform(c_.crown_width_min, c_.crown_width_max);
    const int shape = rng_.integer(0, 3);
    const double trunk_h = std::max(2.5, height * rng_.uniform(0.25, 0.45));
    const double trunk_d = rng_.uniform(0.2, 0.5);
    const double porosity = rng_.uniform(0.35, 0.65);
    const double refl = rng_.uniform(0.1, 0.3);
    const double twist = rng_.uniform(-0.8, 0.8);
    // 0.71 w: a crown layer turned by its twist still ends inside the kerb line.
    double o = rng_.uniform(0.71 * width + 0.1, 0.71 * width + 4.0);
    if (!claim(rs, along, o, trunk_d + 1.0, trunk_d + 1.0, 0.0, 0.2))
    {
      return;
    }
    // Width factors of the crown's layers, bottom up.
    static const std::vector<double> layers[4] = {{0.7, 1.0, 0.7}, {1.0, 0.65, 0.3}, {0.5, 0.4}, {1.0, 0.75}};
    const double crown_h = std::max(1.5, (shape == 3 ? 0.7 : 1.0) * (height - trunk_h));
    const Eigen::Vector2d c = rs.at(along, o);
    std::vector<Occluder> b = {box(c, rs.yaw, trunk_d, trunk_d, 0.0, trunk_h + 0.3, 0.2, OccluderKind::kVegetation)};
    const auto& f = layers[shape];
    const double layer_h = crown_h / f.size();
    // Each layer is a few porous clumps spread over its width, some a gap apart: real crowns
    // return points from clumps of leaves at several depths, not from one closed surface.
    for (std::size_t k = 0; k < f.size(); ++k)
    {
      const double s = width * f[k];
      const int blobs =
          std::max(1, std::min(c_.crown_clumps, static_cast<int>(std::round(s * rng_.uniform(0.8, 1.6)))));
      for (int q = 0; q < blobs; ++q)
      {
        const double bs = blobs == 1 ? s : std::min(s, rng_.uniform(0.6, 1.6));
        const double dx = rng_.uniform(-0.5, 0.5) * (s - bs);
        const double dy = rng_.uniform(-0.5, 0.5) * (s - bs);
        const double bh = std::min(layer_h, rng_.uniform(0.6, 1.6));
        const double dz = rng_.uniform(0.0, 1.0) * (layer_h - bh);
        const Eigen::Vector2d bc = c + rs.d * dx + rs.out * dy;
        b.push_back(box(bc, rs.yaw + twist * (k + q), bs, bs, trunk_h + k * layer_h + dz, bh, refl,
                        OccluderKind::kVegetation, porosity));
      }
    }
    add(b, OccluderKind::kVegetation);
  }

  // A bed of small shrubs, some touching, some a gap apart.
  void shrubBed(const Roadside& rs, double along)
  {
    const int n = rng_.integer(3, 10);
    double o = rng_.uniform(0.8, 5.5);
    std::vector<double> sizes;
    std::vector<double> heights;
    std::vector<double> gaps;
    double len = 0.0;
    for (int k = 0; k < n; ++k)
    {
      sizes.push_back(rng_.uniform(0.4, 1.2));
      heights.push_back(rng_.uniform(0.4, 1.0));
      gaps.push_back(rng_.uniform(0.2, 1.5));
      len += sizes.back() + (k + 1 < n ? gaps.back() : 0.0);
    }
    const double refl = rng_.uniform(0.1, 0.25);
    if (!claim(rs, along, o, len, 1.2, 0.0))
    {
      return;
    }
    std::vector<Occluder> b;
    double u = along - len / 2.0;
    for (int k = 0; k < n; ++k)
    {
      b.push_back(box(rs.at(u + sizes[k] / 2.0, o), rs.yaw, sizes[k], sizes[k], 0.0, heights[k], refl,
                      OccluderKind::kVegetation, 0.25));
      u += sizes[k] + gaps[k];
    }
    add(b, OccluderKind::kVegetation);
  }

  void bush(const Roadside& rs, double along)
  {
    const double s = rng_.uniform(0.8, std::max(0.8, c_.bush_size_max));
    const double h = rng_.uniform(0.5, 1.6);
    const bool pair = rng_.chance(0.4);
    double o = rng_.uniform(0.8, 5.0) + s / 2.0;
    const double refl = rng_.uniform(0.1, 0.25);
    const double yaw = rng_.uniform(-0.8, 0.8);
    if (!claim(rs, along, o, pair ? 1.6 * s : s, s, 0.0))
    {
      return;
    }
    std::vector<Occluder> b = {box(rs.at(along - (pair ? 0.3 * s : 0.0), o), rs.yaw + yaw, s, s, 0.0, h, refl,
                                   OccluderKind::kVegetation, 0.3)};
    if (pair)
    {
      b.push_back(box(rs.at(along + 0.4 * s, o), rs.yaw - yaw, 0.7 * s, 0.7 * s, 0.0, 0.8 * h, refl,
                      OccluderKind::kVegetation, 0.3));
    }
    add(b, OccluderKind::kVegetation);
  }

  // A bin (sometimes two), a bench facing the road or a utility box.
  void furniture(const Roadside& rs, double along)
  {
    const double u = rng_.uniform();
    double o = rng_.uniform(0.6, 3.0);
    const double refl = rng_.uniform(0.2, 0.45);
    const double a = rng_.uniform(0.45, 0.6);
    const double b_len = rng_.uniform(1.5, 2.0);
    const double bx_l = rng_.uniform(0.6, 1.4);
    const double bx_w = rng_.uniform(0.4, 0.8);
    const double bx_h = rng_.uniform(1.0, 1.7);
    const double bin_h = rng_.uniform(0.8, 1.1);
    if (u < 0.45)
    {
      const bool two = rng_.chance(0.4);
      if (claim(rs, along, o, two ? 2.0 * a + 0.2 : a, a, 0.0))
      {
        std::vector<Occluder> b = {box(rs.at(along - (two ? a / 2.0 + 0.1 : 0.0), o), rs.yaw, a, a, 0.0, bin_h, refl,
                                       OccluderKind::kFurniture)};
        if (two)
        {
          b.push_back(box(rs.at(along + a / 2.0 + 0.1, o), rs.yaw, a, a, 0.0, bin_h, refl, OccluderKind::kFurniture));
        }
        add(b, OccluderKind::kFurniture);
      }
    }
    else if (u < 0.7)
    {
      if (claim(rs, along, o, b_len, 0.6, 0.0))
      {
        add({box(rs.at(along, o), rs.yaw, b_len, 0.45, 0.0, 0.45, refl, OccluderKind::kFurniture),
             box(rs.at(along, o + 0.25), rs.yaw, b_len, 0.08, 0.45, 0.4, refl, OccluderKind::kFurniture)},
            OccluderKind::kFurniture);
      }
    }
    else if (claim(rs, along, o, bx_l, bx_w, 0.0))
    {
      add({box(rs.at(along, o), rs.yaw, bx_l, bx_w, 0.0, bx_h, refl + 0.05, OccluderKind::kFurniture)},
          OccluderKind::kFurniture);
    }
  }

  void bollards(const Roadside& rs, double along)
  {
    const int n = rng_.integer(3, 8);
    const double gap = rng_.uniform(1.2, 1.8);
    const double d = rng_.uniform(0.15, 0.25);
    const double h = rng_.uniform(0.6, 1.0);
    double o = rng_.uniform(0.35, 0.5);
    const double len = (n - 1) * gap + d;
    if (!claim(rs, along, o, len, d, 0.0, 0.2))
    {
      return;
    }
    std::vector<Occluder> b;
    for (int k = 0; k < n; ++k)
    {
      b.push_back(
          box(rs.at(along - len / 2.0 + d / 2.0 + k * gap, o), rs.yaw, d, d, 0.0, h, 0.35, OccluderKind::kFurniture));
    }
    add(b, OccluderKind::kFurniture);
  }

  // A row of parked bicycles (porous frame + handlebar) and scooters (solid body + shield),
  // across the sidewalk or angled.
  void bikeRow(const Roadside& rs, double along)
  {
    const int n = rng_.integer(3, std::max(3, c_.bike_row_max));
    const double gap = rng_.uniform(0.6, 0.9);
    const double angle = rng_.uniform(-0.4, 0.4);
    double o = rng_.uniform(1.2, 3.5);
    const double len = n * gap;
    std::vector<double> draws;
    for (int k = 0; k < n; ++k)
    {
      draws.push_back(rng_.uniform());
      draws.push_back(rng_.uniform());
    }
    if (!claim(rs, along, o, len, 1.9, 0.0, 0.2))
    {
      return;
    }
    std::vector<Occluder> b;
    const double yaw = rs.yaw + M_PI / 2.0 + angle;
    const Eigen::Vector2d f(std::cos(yaw), std::sin(yaw));
    for (int k = 0; k < n; ++k)
    {
      const Eigen::Vector2d c = rs.at(along - len / 2.0 + (k + 0.5) * gap, o);
      const double refl = 0.2 + 0.3 * draws[2 * k + 1];
      if (draws[2 * k] < 0.55)
      {
        b.push_back(box(c, yaw, 1.7, 0.12, 0.0, 1.0, refl, OccluderKind::kTwoWheeler, 0.55));
        b.push_back(box(c + f * 0.6, yaw, 0.08, 0.55, 0.95, 0.08, refl, OccluderKind::kTwoWheeler));
      }
      else
      {
        b.push_back(box(c, yaw, 1.7, 0.4, 0.15, 0.7, refl + 0.1, OccluderKind::kTwoWheeler, 0.1));
        b.push_back(box(c + f * 0.65, yaw, 0.15, 0.6, 0.6, 0.5, refl + 0.1, OccluderKind::kTwoWheeler));
      }
    }
    add(b, OccluderKind::kTwoWheeler);
  }

  Scenario& sc_;
  Intersection& world_;
  const ClutterConfig& c_;
  Rng rng_;
  Grid grid_;
  std::vector<Rect2> buildings_;
  std::vector<Occluder> placed_;
  ClutterSummary summary_;
};
}  // namespace

void ClutterConfig::validate(const std::string& source) const
{
  auto need = [&](bool ok, const char* field, const char* what)
  {
    if (!ok)
    {
      throw Error(source, field, what);
    }
  };
  auto finite = [](double v) { return std::isfinite(v); };
  need(finite(length) && length >= 0.0 && length <= 400.0, "length", "must be in [0, 400] m");
  need(finite(corner_clearance) && corner_clearance >= 0.0, "corner_clearance", "must be >= 0");
  need(finite(lane_margin) && lane_margin >= 0.0, "lane_margin", "must be >= 0");
  for (const auto& [v, name] : std::vector<std::pair<double, const char*>>{{tree_spacing, "tree_spacing"},
                                                                           {bush_spacing, "bush_spacing"},
                                                                           {shrub_bed_spacing, "shrub_bed_spacing"},
                                                                           {light_spacing, "light_spacing"},
                                                                           {sign_spacing, "sign_spacing"},
                                                                           {furniture_spacing, "furniture_spacing"},
                                                                           {bollard_spacing, "bollard_spacing"},
                                                                           {bike_row_spacing, "bike_row_spacing"}})
  {
    // Spacings under 1 m would pack items closer than their own sizes.
    need(finite(v) && (v == 0.0 || v >= 1.0), name, "must be 0 (none) or >= 1 m");
  }
  need(finite(post_spacing) && post_spacing >= 0.5, "post_spacing", "must be >= 0.5 m");
  need(finite(tree_height_min) && tree_height_min >= 3.0 && tree_height_max >= tree_height_min &&
           tree_height_max <= 40.0,
       "tree_height_min", "tree heights must satisfy 3 <= min <= max <= 40 m");
  need(finite(crown_width_min) && crown_width_min >= 0.5 && crown_width_max >= crown_width_min &&
           crown_width_max <= 15.0,
       "crown_width_min", "crown widths must satisfy 0.5 <= min <= max <= 15 m");
  need(finite(bush_size_max) && bush_size_max >= 0.8 && bush_size_max <= 6.0, "bush_size_max", "must be in [0.8, 6] m");
  for (const auto& [v, name] :
       std::vector<std::pair<double, const char*>>{{hedge_chance, "hedge_chance"},
                                                   {fence_chance, "fence_chance"},
                                                   {guard_rail_chance, "guard_rail_chance"},
                                                   {traffic_light_chance, "traffic_light_chance"}})
  {
    need(finite(v) && v >= 0.0 && v <= 1.0, name, "must be a probability in [0, 1]");
  }
  need(bike_row_max >= 3 && bike_row_max <= 50, "bike_row_max", "must be in [3, 50]");
  need(crown_clumps >= 1 && crown_clumps <= 12, "crown_clumps", "must be in [1, 12]");
}

ClutterConfig loadClutterConfig(const std::string& path)
{
  YAML::Node root;
  try
  {
    root = YAML::LoadFile(path);
  }
  catch (const YAML::Exception& e)
  {
    throw Error(path, "", std::string("cannot read the clutter config: ") + e.what());
  }
  ClutterConfig c;
  if (!root || root.IsNull())
  {
    c.validate(path);
    return c;
  }
  if (!root.IsMap())
  {
    throw Error(path, "", "the clutter config must be a mapping of keys to values");
  }
  auto number = [](double& field) { return [&field](const YAML::Node& v) { field = v.as<double>(); }; };
  const std::map<std::string, std::function<void(const YAML::Node&)>> keys = {
      {"enabled", [&](const YAML::Node& v) { c.enabled = v.as<bool>(); }},
      {"facades", [&](const YAML::Node& v) { c.facades = v.as<bool>(); }},
      {"bike_row_max", [&](const YAML::Node& v) { c.bike_row_max = v.as<int>(); }},
      {"crown_clumps", [&](const YAML::Node& v) { c.crown_clumps = v.as<int>(); }},
      {"length", number(c.length)},
      {"corner_clearance", number(c.corner_clearance)},
      {"lane_margin", number(c.lane_margin)},
      {"tree_spacing", number(c.tree_spacing)},
      {"tree_height_min", number(c.tree_height_min)},
      {"tree_height_max", number(c.tree_height_max)},
      {"crown_width_min", number(c.crown_width_min)},
      {"crown_width_max", number(c.crown_width_max)},
      {"bush_spacing", number(c.bush_spacing)},
      {"bush_size_max", number(c.bush_size_max)},
      {"shrub_bed_spacing", number(c.shrub_bed_spacing)},
      {"hedge_chance", number(c.hedge_chance)},
      {"fence_chance", number(c.fence_chance)},
      {"guard_rail_chance", number(c.guard_rail_chance)},
      {"post_spacing", number(c.post_spacing)},
      {"light_spacing", number(c.light_spacing)},
      {"sign_spacing", number(c.sign_spacing)},
      {"traffic_light_chance", number(c.traffic_light_chance)},
      {"furniture_spacing", number(c.furniture_spacing)},
      {"bollard_spacing", number(c.bollard_spacing)},
      {"bike_row_spacing", number(c.bike_row_spacing)},
  };
  for (const auto& kv : root)
  {
    const std::string key = kv.first.as<std::string>();
    const auto it = keys.find(key);
    if (it == keys.end())
    {
      throw Error(path, key, "unknown clutter key");
    }
    try
    {
      it->second(kv.second);
    }
    catch (const YAML::Exception& e)
    {
      throw Error(path, key, std::string("bad value: ") + e.what());
    }
  }
  c.validate(path);
  return c;
}

ClutterSummary addClutter(Scenario& scenario, const ClutterConfig& config, std::uint64_t seed)
{
  config.validate("clutter config");
  if (!config.enabled || config.length <= 0.0)
  {
    ClutterSummary none;
    none.items.assign(static_cast<int>(OccluderKind::kCount), 0);
    return none;
  }
  return Placer(scenario, config, seed).run();
}

}  // namespace sim
}  // namespace dh_vlm
