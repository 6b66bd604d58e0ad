// The planner head of an ego model folder without the backbone (see planner_head_file.h).
#include "dh_vlm/cooperative/planner_head_file.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/model/dhvlm_config.h"
#include "dh_vlm/nn/safetensors.h"

#include <cmath>
#include <filesystem>

namespace dh_vlm
{
namespace cooperative
{
namespace
{
std::string shapeText(const std::vector<int64_t>& s)
{
  std::string out = "[";
  for (std::size_t i = 0; i < s.size(); ++i)
  {
    out += (i ? ", " : "") + std::to_string(s[i]);
  }
  return out + "]";
}
}  // namespace

PlannerHeadFile::PlannerHeadFile(const std::string& folder)
{
  namespace fs = std::filesystem;
  const std::string cfg_path = (fs::path(folder) / "dhvlm.yaml").string();
  if (!fs::exists(cfg_path))
  {
    throw Error(cfg_path, "", "not found: not a DH-VLM model folder");
  }
  const model::DhVlmConfig cfg = model::loadDhVlmConfig(cfg_path);
  if (cfg.role != model::Role::kEgo)
  {
    throw Error(cfg_path, "role", std::string("is ") + model::roleName(cfg.role) + ", the planner needs an ego model");
  }
  name_ = cfg.name;
  head_ = std::make_unique<model::PlannerHead>(cfg.planner, weights_);
  const std::string heads_path = (fs::path(folder) / "heads.safetensors").string();
  nn::SafetensorsFile file(heads_path);
  torch::NoGradGuard no_grad;
  for (const model::HeadWeightSpec& spec : weights_.specs())
  {
    const auto it = file.entries().find(spec.name);
    if (it == file.entries().end())
    {
      throw Error(heads_path, spec.name, "missing planner weight (expected shape " + shapeText(spec.shape) + ")");
    }
    if (it->second.shape != spec.shape)
    {
      throw Error(heads_path, spec.name,
                  "shape " + shapeText(it->second.shape) + " in the file, expected " + shapeText(spec.shape));
    }
    weights_.at(spec.name).copy_(file.tensor(spec.name).to(torch::kFloat32));
  }
}

std::vector<Eigen::Vector2d> PlannerHeadFile::plan(const std::vector<float>& state) const
{
  if (static_cast<int64_t>(state.size()) != hidden())
  {
    throw Error("", "planning state",
                std::to_string(state.size()) + " values, the planner head takes " + std::to_string(hidden()));
  }
  for (std::size_t i = 0; i < state.size(); ++i)
  {
    if (!std::isfinite(state[i]))
    {
      throw Error("", "planning state", "value " + std::to_string(i) + " is not finite");
    }
  }
  torch::NoGradGuard no_grad;
  const torch::Tensor s =
      torch::from_blob(const_cast<float*>(state.data()), {1, hidden()}, torch::kFloat32).clone();  // [1, He]
  const torch::Tensor w = head_->forward(s).waypoints[0].contiguous();                             // [N, 2]
  std::vector<Eigen::Vector2d> out(static_cast<std::size_t>(w.size(0)));
  const float* p = w.data_ptr<float>();
  for (std::size_t k = 0; k < out.size(); ++k)
  {
    out[k] = Eigen::Vector2d(p[2 * k], p[2 * k + 1]);
  }
  return out;
}

}  // namespace cooperative
}  // namespace dh_vlm
