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

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/compute_path.h"
#include "dh_vlm/nn/model_config.h"
#include "dh_vlm/nn/qwen2_model.h"
#include "dh_vlm/nn/runtime.h"
#include "dh_vlm/nn/tensor_dump.h"
#include "dh_vlm/text/tokenizer.h"

namespace
{
struct Option
{
  std::string name;
  std::string help;
  std::string value;
  bool given = false;
};

// Options by name; adding one is a line in main().
class Args
{
public:
  void add(const std::string& name, const std::string& help, const std::string& fallback = "")
  {
    options_[name] = {name, help, fallback, false};
    order_.push_back(name);
  }
  void parse(int argc, char** argv)
  {
    for (int i = 1; i < argc; ++i)
    {
      const std::string a = argv[i];
      if (a == "-h" || a == "--help")
        throw std::invalid_argument("");
      if (a.rfind("--", 0) != 0 || !options_.count(a.substr(2)))
        throw std::invalid_argument("unknown argument " + a);
      if (i + 1 >= argc)
        throw std::invalid_argument(a + " needs a value");
      Option& o = options_[a.substr(2)];
      o.value = argv[++i];
      o.given = true;
    }
  }
  const std::string& get(const std::string& name) const
  {
    return options_.at(name).value;
  }
  bool given(const std::string& name) const
  {
    return options_.at(name).given;
  }
  std::string usage(const std::string& program) const
  {
    std::ostringstream os;
    os << "usage: " << program << " [options]\n";
    for (const auto& n : order_)
      os << "  --" << n << "  " << options_.at(n).help << "\n";
    return os.str();
  }

private:
  std::map<std::string, Option> options_;
  std::vector<std::string> order_;
};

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
  dh_vlm::nn::configureCpuThreads(argv);
  Args args;
  args.add("model", "Hugging Face folder (config.json + safetensors) or config/models YAML naming weights");
  args.add("tokens", "comma-separated token ids, e.g. 5,17,200");
  args.add("prompt", "text to tokenize instead of --tokens", "");
  args.add("tokenizer", "tokenizer.json for --prompt (default: the one in the model folder)", "");
  args.add("chat", "1: wrap --prompt as a user turn of the Qwen chat template with generation prompt", "0");
  args.add("layers", "comma-separated decoder layers whose output residual stream to dump", "");
  args.add("dump", "output folder for logits.f32, result_norm.f32, l_out_{i}.f32 and index.json", "");
  args.add("dtype", "compute precision: f32 or bf16", "f32");
  args.add("storage",
           "weight storage: f32, f16 or bf16 (default: the compute dtype, but bf16 checkpoints stay bf16 for f32 "
           "compute)",
           "");
  args.add("threads", "torch threads", "2");
  try
  {
    args.parse(argc, argv);
  }
  catch (const std::invalid_argument& e)
  {
    if (e.what()[0] != '\0')
      std::cerr << "llm_forward: " << e.what() << "\n";
    std::cerr << args.usage("llm_forward");
    return e.what()[0] == '\0' ? 0 : 2;
  }
  try
  {
    if (!args.given("model"))
      throw dh_vlm::Error("", "--model", "required");
    if (args.given("tokens") && args.given("prompt"))
      throw dh_vlm::Error("", "--prompt", "give either --tokens or --prompt, not both");
    std::vector<int64_t> tokens;
    if (args.given("prompt"))
    {
      const std::string path =
          args.given("tokenizer") ? args.get("tokenizer") : defaultTokenizerPath(args.get("model"));
      const auto tokenizer = dh_vlm::text::Tokenizer::fromFile(path);
      std::string text = args.get("prompt");
      if (args.get("chat") == "1")
        text = dh_vlm::text::applyChatTemplate({{"user", text}}, true);
      else if (args.get("chat") != "0")
        throw dh_vlm::Error("", "--chat", "must be 0 or 1, got '" + args.get("chat") + "'");
      for (const int32_t id : tokenizer.encode(text))
        tokens.push_back(id);
      std::cout << "llm_forward: prompt is " << tokens.size() << " tokens:";
      for (const int64_t id : tokens)
        std::cout << " " << id;
      std::cout << "\n";
    }
    else
    {
      tokens = parseList(args.get("tokens"), "--tokens");
    }
    if (tokens.empty())
      throw dh_vlm::Error("", "--tokens", "required (at least one token id, or --prompt TEXT)");
    const std::vector<int64_t> layers = parseList(args.get("layers"), "--layers");
    dh_vlm::nn::ComputeOptions options;
    options.compute = dh_vlm::nn::parseDtype(args.get("dtype"), "--dtype");
    // bf16 checkpoints (Qwen2.5's) stay bf16 under fp32 compute: the kernels widen them
    // exactly in registers, so the results are those of an fp32 copy at half the memory.
    if (!args.get("storage").empty())
      options.storage = dh_vlm::nn::parseDtype(args.get("storage"), "--storage");
    else if (options.compute == torch::kFloat32 &&
             dh_vlm::nn::Qwen2Model::checkpointDtype(args.get("model")) == torch::kBFloat16)
      options.storage = torch::kBFloat16;
    else
      options.storage = options.compute;
    options.threads = static_cast<int>(parseList(args.get("threads"), "--threads").at(0));
    auto model = dh_vlm::nn::Qwen2Model::fromPretrained(args.get("model"), options);
    const auto dump = dh_vlm::nn::forwardForDump(*model, tokens, layers);
    const torch::Tensor last = dump.at("logits")[-1];
    const auto top = last.topk(std::min<int64_t>(5, last.size(0)));
    std::cout << "llm_forward: " << tokens.size() << " tokens, vocab " << last.size(0) << ", next-token top-5:";
    for (int64_t i = 0; i < std::get<0>(top).size(0); ++i)
      std::cout << " " << std::get<1>(top)[i].item<int64_t>() << " (" << std::get<0>(top)[i].item<float>() << ")";
    std::cout << "\n";
    if (!args.get("dump").empty())
    {
      dh_vlm::nn::writeTensorDump(args.get("dump"), tokens, dump);
      std::cout << "llm_forward: wrote " << dump.size() << " tensors to " << args.get("dump") << "\n";
    }
  }
  catch (const std::exception& e)
  {
    std::cerr << "llm_forward: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
