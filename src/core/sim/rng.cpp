// Portable distributions of the generator's random number source.
#include "dh_vlm/sim/rng.h"

#include <cmath>

namespace dh_vlm
{
namespace sim
{
int Rng::integer(int lo, int hi)
{
  if (hi <= lo)
  {
    return lo;
  }
  const std::uint64_t range = static_cast<std::uint64_t>(static_cast<std::int64_t>(hi) - lo) + 1;
  // Largest multiple of range below 2^64: values above it would bias the modulo.
  const std::uint64_t limit = (~std::uint64_t(0)) - ((~std::uint64_t(0)) % range + 1) % range;
  std::uint64_t value = engine_();
  while (value > limit)
  {
    value = engine_();
  }
  return static_cast<int>(lo + static_cast<std::int64_t>(value % range));
}

double Rng::normal()
{
  // 1 - uniform() lies in (0, 1], so the logarithm is finite.
  const double u1 = 1.0 - uniform();
  const double u2 = uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

}  // namespace sim
}  // namespace dh_vlm
