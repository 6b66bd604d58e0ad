// Seeded random numbers for the synthetic data generator. The distributions are written
// here (not std::uniform_real_distribution & co., whose output differs between standard
// libraries) so that the same seed gives byte-identical data sets everywhere.
#pragma once

#include <cstdint>
#include <random>

namespace dh_vlm
{
namespace sim
{
class Rng
{
public:
  explicit Rng(std::uint64_t seed) : engine_(seed) {}

  // Raw 64 random bits (std::mt19937_64 is specified exactly by the standard).
  std::uint64_t bits()
  {
    return engine_();
  }
  // Uniform in [0, 1) from the top 53 bits.
  double uniform()
  {
    return static_cast<double>(engine_() >> 11) * (1.0 / 9007199254740992.0);
  }
  double uniform(double lo, double hi)
  {
    return lo + (hi - lo) * uniform();
  }
  // Uniform integer in [lo, hi] (inclusive); rejection sampling keeps it unbiased.
  int integer(int lo, int hi);
  // Standard normal by the Box-Muller transform (one value per call, no caching, so
  // the stream does not depend on call parity).
  double normal();
  double normal(double mean, double sigma)
  {
    return mean + sigma * normal();
  }
  bool chance(double p)
  {
    return uniform() < p;
  }
  // A seed for a child generator, so that independent parts (one per sequence) do
  // not shift each other's streams.
  std::uint64_t split()
  {
    return engine_() ^ 0x9E3779B97F4A7C15ULL;
  }

private:
  std::mt19937_64 engine_;
};

}  // namespace sim
}  // namespace dh_vlm
