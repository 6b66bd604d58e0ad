// llm_forward: one forward pass of a Qwen2 model for inspection. Writes the logits at every
// position, the final-norm states and the chosen layers' residual streams as raw float32
// files with an index.json of shapes (the layout of test/data/golden/qwen2-tiny).
//
//   rosrun dh_vlm llm_forward --model DIR|CONFIG.yaml --tokens 5,17,200 [--layers 0,3,7]
//                             [--dump OUTDIR] [--dtype f32|bf16] [--storage f32|f16|bf16]
//   rosrun dh_vlm llm_forward --model DIR --prompt "Turn left?" [--chat] [--tokenizer FILE]
#include <filesystem>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/model_config.h"
#include "dh_vlm/nn/qwen2_plan.h"
#include "dh_vlm/nn/runtime.h"
#include "dh_vlm/nn/tensor_dump.h"
#include "dh_vlm/text/tokenizer.h"

namespace
{
std::vector<int64_t> parseList(const std::string& text, const std::string& field)
{
  std::vector<int64_t> out;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');)
  {
    if (item.empty())
      continue;
    try
    {
      size_t used = 0;
      out.push_back(std::stoll(item, &used));
      if (used != item.size())
        throw std::invalid_argument(item);
    }
    catch (const std::exception&)
    {
      throw dh_vlm::Error("", field, "'" + item + "' is not an integer");
    }
  }
  return out;
}

// The tokenizer a model folder ships beside its weights: DIR/tokenizer.json for a HF folder,
// WEIGHTS/tokenizer.json for a YAML config that names a weights folder.
std::string defaultTokenizerPath(const std::string& model)
{
  namespace fs = std::filesystem;
  if (fs::is_directory(model))
    return (fs::path(model) / "tokenizer.json").string();
  const dh_vlm::nn::ModelConfig config = dh_vlm::nn::loadModelConfig(model);
  if (config.weights.empty())
    throw dh_vlm::Error(model, "weights", "names no weights folder; pass --tokenizer FILE with --prompt");
  return (fs::path(config.weights) / "tokenizer.json").string();
}
}  // namespace

int main(int argc, char** argv)
{
  CLI::App app(
      "One forward pass of a Qwen2 model: next-token top-5, and a dump of logits, final-norm states and "
      "chosen layers' residual streams.",
      "llm_forward");
  dh_vlm::tools::configureApp(app);
  std::string model, tokens_text, prompt, tokenizer_path, layers_text, dump_dir, dtype = "f32", storage;
  int chat = 0;
  long long threads = 2;
  bool tune = false;
  app.add_option("--model", model,
                 "Hugging Face folder (config.json + safetensors) or config/models YAML naming "
                 "weights")
      ->required();
  app.add_option("--tokens", tokens_text, "comma-separated token ids, e.g. 5,17,200");
  app.add_option("--prompt", prompt, "text to tokenize instead of --tokens");
  app.add_option("--tokenizer", tokenizer_path, "tokenizer.json for --prompt (default: the one in the model folder)");
  app.add_option("--chat", chat, "1: wrap --prompt as a user turn of the Qwen chat template with generation prompt")
      ->check(CLI::IsMember({0, 1}));
  app.add_option("--layers", layers_text, "comma-separated decoder layers whose output residual stream to dump");
  app.add_option("--dump", dump_dir, "output folder for logits.f32, result_norm.f32, l_out_{i}.f32 and index.json");
  app.add_option("--dtype", dtype, "compute precision")->check(CLI::IsMember({"f32", "bf16"}));
  app.add_option("--storage", storage,
                 "weight storage (default: the compute dtype, but bf16 checkpoints stay bf16 for f32 compute)")
      ->check(CLI::IsMember({"f32", "f16", "bf16"}));
  app.add_option("--threads", threads, "compute threads")->check(dh_vlm::tools::integerIn(1, 256));
  app.add_flag("--tune", tune, "time the kernel candidates at load instead of the fixed rule");
  app.get_option("--tokens")->excludes(app.get_option("--prompt"));
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
    return *code;
  dh_vlm::nn::configureToolProcess(argv, static_cast<int>(threads));
  try
  {
    std::vector<int64_t> tokens;
    if (!prompt.empty())
    {
      const std::string path = !tokenizer_path.empty() ? tokenizer_path : defaultTokenizerPath(model);
      const auto tokenizer = dh_vlm::text::Tokenizer::fromFile(path);
      std::string text = prompt;
      if (chat == 1)
        text = dh_vlm::text::applyChatTemplate({{"user", text}}, true);
      for (const int32_t id : tokenizer.encode(text))
        tokens.push_back(id);
      std::cout << "llm_forward: prompt is " << tokens.size() << " tokens:";
      for (const int64_t id : tokens)
        std::cout << " " << id;
      std::cout << "\n";
    }
    else
    {
      tokens = parseList(tokens_text, "--tokens");
    }
    if (tokens.empty())
      throw dh_vlm::Error("", "--tokens", "required (at least one token id, or --prompt TEXT)");
    const std::vector<int64_t> layers = parseList(layers_text, "--layers");
    dh_vlm::nn::ComputeOptions options;
    options.compute = dh_vlm::nn::parseDtype(dtype, "--dtype");
    options.tune = tune;
    // bf16 checkpoints (Qwen2.5's) stay bf16 under fp32 compute: the kernels widen them
    // exactly in registers, so the results are those of an fp32 copy at half the memory.
    if (!storage.empty())
      options.storage = dh_vlm::nn::parseDtype(storage, "--storage");
    else if (options.compute == torch::kFloat32 && dh_vlm::nn::Qwen2Weights::checkpointDtype(model) == torch::kBFloat16)
      options.storage = torch::kBFloat16;
    else
      options.storage = options.compute;
    std::shared_ptr<const dh_vlm::nn::Qwen2Plan> plan;
    {
      dh_vlm::nn::LoadHeapScope load_heap;
      plan = dh_vlm::nn::Qwen2Plan::fromPretrained(model, options);
    }
    const auto dump = dh_vlm::nn::forwardForDump(*plan, tokens, layers);
    const torch::Tensor last = dump.at("logits")[-1];
    const auto top = last.topk(std::min<int64_t>(5, last.size(0)));
    std::cout << "llm_forward: " << tokens.size() << " tokens, vocab " << last.size(0) << ", next-token top-5:";
    for (int64_t i = 0; i < std::get<0>(top).size(0); ++i)
      std::cout << " " << std::get<1>(top)[i].item<int64_t>() << " (" << std::get<0>(top)[i].item<float>() << ")";
    std::cout << "\n";
    if (!dump_dir.empty())
    {
      dh_vlm::nn::writeTensorDump(dump_dir, tokens, dump);
      std::cout << "llm_forward: wrote " << dump.size() << " tensors to " << dump_dir << "\n";
    }
  }
  catch (const std::exception& e)
  {
    std::cerr << "llm_forward: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
