// Open-loop planning metrics (planning_metrics.h).
#include "dh_vlm/dataset/planning_metrics.h"

#include "dh_vlm/common/error.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace dataset
{
const char* collisionProtocolName(CollisionProtocol p)
{
  return p == CollisionProtocol::kUniV2X ? "univ2x" : "oriented";
}

bool inUniV2xOccupancy(data::ObjectClass cls)
{
  switch (cls)
  {
    case data::ObjectClass::kCar:
    case data::ObjectClass::kTruck:
    case data::ObjectClass::kVan:
    case data::ObjectClass::kBus:
    case data::ObjectClass::kCyclist:
    case data::ObjectClass::kTricyclist:
    case data::ObjectClass::kMotorcyclist:
      return true;
    default:
      return false;
  }
}

std::vector<double> trajectoryHeadings(const std::vector<Eigen::Vector2d>& xy)
{
  std::vector<double> out(xy.size(), 0.0);
  double last = 0.0;
  for (std::size_t k = 0; k < xy.size(); ++k)
  {
    const Eigen::Vector2d prev = k == 0 ? Eigen::Vector2d::Zero() : xy[k - 1];
    const Eigen::Vector2d next = k + 1 < xy.size() ? xy[k + 1] : xy[k];
    Eigen::Vector2d d = next - prev;
    if (d.norm() < 0.1)
    {
      d = xy[k] - prev;
    }
    if (d.norm() >= 0.1)
    {
      last = std::atan2(d.y(), d.x());
    }
    out[k] = last;
  }
  return out;
}

namespace
{
// UniAD's rasterised test: cells of the grid whose centres lie in the axis-aligned ego
// rectangle, against cells whose centres lie in a vehicle box.
int univ2xCollision(const Eigen::Vector2d& xy, const std::vector<GtAgent>& agents, const CollisionConfig& c)
{
  const double cx = xy.x() + c.univ2x_forward_shift;
  const double cy = xy.y();
  const double hx = c.ego_length / 2.0;
  const double hy = c.ego_width / 2.0;
  const int n = static_cast<int>(std::lround((c.univ2x_grid_max - c.univ2x_grid_min) / c.univ2x_cell));
  const auto cellLo = [&](double lo)
  { return std::max(0, static_cast<int>(std::ceil((lo - c.univ2x_grid_min) / c.univ2x_cell - 0.5))); };
  const auto cellHi = [&](double hi)
  { return std::min(n - 1, static_cast<int>(std::floor((hi - c.univ2x_grid_min) / c.univ2x_cell - 0.5))); };
  const int ix0 = cellLo(cx - hx), ix1 = cellHi(cx + hx);
  const int iy0 = cellLo(cy - hy), iy1 = cellHi(cy + hy);
  for (std::size_t a = 0; a < agents.size(); ++a)
  {
    if (!inUniV2xOccupancy(agents[a].type))
    {
      continue;
    }
    const OrientedRect box = footprint(agents[a].box);
    // Quick reject by distance.
    if ((box.center - Eigen::Vector2d(cx, cy)).norm() > 0.5 * (std::hypot(box.length, box.width) + c.ego_length + 1.0))
    {
      continue;
    }
    for (int ix = ix0; ix <= ix1; ++ix)
    {
      for (int iy = iy0; iy <= iy1; ++iy)
      {
        const Eigen::Vector2d centre(c.univ2x_grid_min + (ix + 0.5) * c.univ2x_cell,
                                     c.univ2x_grid_min + (iy + 0.5) * c.univ2x_cell);
        if (contains(box, centre))
        {
          return static_cast<int>(a);
        }
      }
    }
  }
  return -1;
}
}  // namespace

int collidingAgent(const Eigen::Vector2d& xy, double heading, const std::vector<GtAgent>& agents,
                   CollisionProtocol protocol, const CollisionConfig& config)
{
  if (protocol == CollisionProtocol::kUniV2X)
  {
    return univ2xCollision(xy, agents, config);
  }
  const Eigen::Vector2d dir(std::cos(heading), std::sin(heading));
  const OrientedRect ego{xy + dir * config.oriented_forward_shift, heading, config.ego_length, config.ego_width};
  for (std::size_t a = 0; a < agents.size(); ++a)
  {
    if (overlaps(ego, footprint(agents[a].box)))
    {
      return static_cast<int>(a);
    }
  }
  return -1;
}

std::array<int, kFutureSteps> trajectoryCollisions(const std::vector<Eigen::Vector2d>& xy,
                                                   const std::vector<double>& headings,
                                                   const std::array<FutureAgents, kFutureSteps>& future,
                                                   CollisionProtocol protocol, const CollisionConfig& config)
{
  if (xy.size() != static_cast<std::size_t>(kFutureSteps) || (!headings.empty() && headings.size() != xy.size()))
  {
    throw Error("", "trajectory", "expected " + std::to_string(kFutureSteps) + " waypoints (and as many headings)");
  }
  const std::vector<double> h = headings.empty() ? trajectoryHeadings(xy) : headings;
  std::array<int, kFutureSteps> out{};
  for (int k = 0; k < kFutureSteps; ++k)
  {
    out[k] = future[k].valid ? collidingAgent(xy[k], h[k], future[k].agents, protocol, config) : -2;
  }
  return out;
}

PlanningMetrics::PlanningMetrics(const CollisionConfig& config) : config_(config) {}

std::vector<Eigen::Vector2d> constantVelocityPlan(const Sample& sample)
{
  std::vector<Eigen::Vector2d> out;
  for (int k = 0; k < kFutureSteps; ++k)
    out.push_back(sample.ego.velocity * (kStepSeconds * (k + 1)));
  return out;
}

void PlanningMetrics::add(const Sample& sample, const std::vector<Eigen::Vector2d>& planned)
{
  add(sample.scenario, sample.future, sample.future_agents, planned);
}

void PlanningMetrics::add(const std::string& family, const data::EgoFuture& truth,
                          const std::array<FutureAgents, kFutureSteps>& future_agents,
                          const std::vector<Eigen::Vector2d>& planned)
{
  add(family, score(truth, future_agents, planned));
}

FrameScore PlanningMetrics::score(const data::EgoFuture& truth,
                                  const std::array<FutureAgents, kFutureSteps>& future_agents,
                                  const std::vector<Eigen::Vector2d>& planned) const
{
  if (planned.size() != static_cast<std::size_t>(kFutureSteps))
  {
    throw Error("", "planned",
                "expected " + std::to_string(kFutureSteps) + " waypoints, got " + std::to_string(planned.size()));
  }
  for (const auto& p : planned)
  {
    if (!p.allFinite())
    {
      throw Error("", "planned", "non-finite waypoint");
    }
  }
  if (truth.xy.size() != planned.size() || truth.valid.size() != planned.size() || truth.yaw.size() != planned.size())
  {
    throw Error("", "future", "the label does not hold 10 waypoints");
  }
  std::array<std::array<int, kFutureSteps>, kNumProtocols> plan_hits{}, truth_hits{};
  for (int p = 0; p < kNumProtocols; ++p)
  {
    const auto protocol = static_cast<CollisionProtocol>(p);
    plan_hits[p] = trajectoryCollisions(planned, {}, future_agents, protocol, config_);
    truth_hits[p] = trajectoryCollisions(truth.xy, truth.yaw, future_agents, protocol, config_);
  }
  FrameScore f;
  for (int h = 0; h < kHorizons; ++h)
  {
    const int k = 2 * h + 1;
    for (int p = 0; p < kNumProtocols; ++p)
      f.plan_hit[p][h] = -1;
    if (!truth.valid[k])
      continue;
    f.counted[h] = true;
    f.l2[h] = (planned[k] - truth.xy[k]).norm();
    if (!future_agents[k].valid)
      continue;
    f.collision_counted[h] = true;
    for (int p = 0; p < kNumProtocols; ++p)
    {
      f.plan_hit[p][h] = std::max(-1, plan_hits[p][k]);
      f.truth_collides[p][h] = truth_hits[p][k] >= 0;
    }
  }
  return f;
}

void PlanningMetrics::add(const std::string& family, const FrameScore& f)
{
  for (Sums* s : {&overall_, &families_[family]})
  {
    ++s->samples;
    for (int h = 0; h < kHorizons; ++h)
    {
      if (!f.counted[h])
        continue;
      ++s->counted[h];
      s->l2[h] += f.l2[h];
      if (!f.collision_counted[h])
        continue;
      ++s->collision_counted[h];
      for (int p = 0; p < kNumProtocols; ++p)
      {
        if (f.plan_hit[p][h] >= 0)
        {
          if (f.truth_collides[p][h])
            ++s->excluded[p][h];
          else
            ++s->collisions[p][h];
        }
      }
    }
  }
}

MetricsRow PlanningMetrics::finish(const Sums& s)
{
  MetricsRow r;
  r.samples = s.samples;
  r.counted = s.counted;
  r.collision_counted = s.collision_counted;
  r.excluded = s.excluded;
  for (int h = 0; h < kHorizons; ++h)
  {
    const double n = static_cast<double>(s.counted[h]);
    r.l2[h] = n > 0 ? s.l2[h] / n : 0.0;
    r.l2_avg += r.l2[h] / kHorizons;
    const double nc = static_cast<double>(s.collision_counted[h]);
    for (int p = 0; p < kNumProtocols; ++p)
    {
      r.collision[p][h] = nc > 0 ? s.collisions[p][h] / nc : 0.0;
      r.collision_avg[p] += r.collision[p][h] / kHorizons;
    }
  }
  return r;
}

MetricsRow PlanningMetrics::overall() const
{
  return finish(overall_);
}

std::map<std::string, MetricsRow> PlanningMetrics::perFamily() const
{
  std::map<std::string, MetricsRow> out;
  for (const auto& [name, sums] : families_)
  {
    out[name] = finish(sums);
  }
  return out;
}

void BandwidthMeter::addMessage(std::size_t bytes)
{
  ++messages_;
  bytes_ += static_cast<double>(bytes);
}

double BandwidthMeter::meanBytes() const
{
  return messages_ ? bytes_ / static_cast<double>(messages_) : 0.0;
}

double BandwidthMeter::bytesPerSecond(double rate_hz) const
{
  return meanBytes() * rate_hz;
}

double guidanceRate(double vehicle_hz, int ratio)
{
  if (ratio < 1)
  {
    throw Error("", "ratio", "must be at least 1");
  }
  return vehicle_hz / ratio;
}

}  // namespace dataset
}  // namespace dh_vlm
