// Helpers shared by the dh_vlm_model tests: error capture, temporary folders, random fills.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <functional>
#include <string>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/common/error.h"

namespace model_test
{
inline std::string errorOf(const std::function<void()>& f)
{
  try
  {
    f();
  }
  catch (const dh_vlm::Error& e)
  {
    return e.what();
  }
  return "";
}

inline std::filesystem::path tempDir(const std::string& name)
{
  const auto p = std::filesystem::temp_directory_path() / ("dh_vlm_model_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p;
}

// Overwrites a registry tensor in place with seeded N(0, std) values (heads keep handles).
inline void fillNormal(torch::Tensor t, uint64_t seed, double std = 1.0)
{
  torch::NoGradGuard no_grad;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  t.normal_(0.0, std, gen);
}

inline torch::Tensor randn(std::vector<int64_t> shape, uint64_t seed, double std = 1.0)
{
  torch::Tensor t = torch::empty(shape, torch::kFloat32);
  fillNormal(t, seed, std);
  return t;
}
}  // namespace model_test
