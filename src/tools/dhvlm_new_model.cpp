// dhvlm_new_model: writes a fresh DH-VLM model folder (model_folder.h) from one of our configs:
// the backbone random (seeded) or taken from a Hugging Face Qwen2 folder (--llm DIR, e.g.
// Qwen2.5-0.5B-Instruct), every head initialised with the seed. The training issue starts
// from such folders; bench_dhvlm --infra-model / --ego-model reads them.
//
//   rosrun dh_vlm dhvlm_new_model --config config/models/dhvlm-ego-tiny.yaml [--llm QWEN_DIR]
//                                 [--guidance-dim H] --seed 1 --out /tmp/ego_model
#include <iostream>
#include <string>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/nn/runtime.h"

int main(int argc, char** argv)
{
  namespace model = dh_vlm::model;
  CLI::App app("Writes a fresh DH-VLM model folder (random or Hugging Face backbone, initialised heads).",
               "dhvlm_new_model");
  dh_vlm::tools::configureApp(app);
  std::string config, llm, out;
  unsigned long long seed = 1;
  long long guidance_dim = 0;
  app.add_option("--config", config, "our model YAML (config/models/dhvlm-*.yaml)")->required();
  app.add_option("--llm", llm, "Hugging Face Qwen2 folder to use as the backbone (default: random)");
  app.add_option("--guidance-dim", guidance_dim,
                 "ego: width of the infrastructure model's z_inf (default: the config's)")
      ->check(dh_vlm::tools::integerIn(1, 1 << 20));
  app.add_option("--seed", seed, "seed of the heads (and of a random backbone)");
  app.add_option("--out", out, "model folder to write")->required();
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
    return *code;
  dh_vlm::nn::configureToolProcess(argv, 1);
  try
  {
    model::DhVlmConfig c = model::loadDhVlmConfig(config);
    if (guidance_dim > 0)
    {
      if (c.role != model::Role::kEgo)
        throw dh_vlm::Error("", "--guidance-dim", "only for an ego config");
      c.idle.infra_hidden = guidance_dim;
      c.finalize(config);
    }
    std::unique_ptr<model::DhVlmModel> m;
    if (c.role == model::Role::kInfrastructure)
      m = model::newInfraModel(c, llm, seed);
    else
      m = model::newEgoModel(c, llm, seed);
    model::saveModelFolder(*m, out);
    std::cout << "dhvlm_new_model: wrote " << out << " (" << model::roleName(m->config().role) << ", backbone "
              << m->backboneParameters() << " parameters, heads " << m->heads().parameterCount() << ")\n";
  }
  catch (const std::exception& e)
  {
    std::cerr << "dhvlm_new_model: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
