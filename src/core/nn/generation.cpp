// Greedy and nucleus sampling over the decoder's next-token logits.
#include "dh_vlm/nn/generation.h"

#include <algorithm>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
int64_t sampleToken(const torch::Tensor& logits, double temperature, double top_p, at::Generator& gen)
{
  const torch::Tensor l = logits.reshape({-1}).to(torch::kFloat32);
  if (temperature <= 0.0)
    return l.argmax().item<int64_t>();
  if (!(top_p > 0.0 && top_p <= 1.0))
    throw Error("", "top_p", "must be in (0, 1]");
  const torch::Tensor probs = torch::softmax(l / temperature, -1);
  const auto sorted = probs.sort(/*dim=*/-1, /*descending=*/true);
  const torch::Tensor p = std::get<0>(sorted), idx = std::get<1>(sorted);
  // Smallest prefix of the sorted distribution whose mass reaches top_p (at least one token).
  const torch::Tensor cum = p.cumsum(0);
  const int64_t keep = std::max<int64_t>(1, (cum < top_p).sum().item<int64_t>() + 1);
  const torch::Tensor kept = p.narrow(0, 0, std::min<int64_t>(keep, p.size(0)));
  const int64_t pick = torch::multinomial(kept / kept.sum(), 1, false, gen).item<int64_t>();
  return idx[pick].item<int64_t>();
}

GenerationResult generate(const Qwen2Plan& model, const std::vector<Segment>& prompt, RunState& state,
                          const GenerationOptions& options, const TokenCallback& callback)
{
  torch::NoGradGuard no_grad;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(options.seed);
  GenerationResult result;
  ForwardOptions fo;
  fo.logits = LogitsMode::Last;
  ForwardOutput out = model.forward(prompt, state, fo);
  for (int64_t i = 0; i < options.max_new_tokens; ++i)
  {
    const int64_t token = sampleToken(out.logits, options.temperature, options.top_p, gen);
    result.tokens.push_back(token);
    const bool go_on = callback ? callback(token, i) : true;
    if (std::find(options.stop_tokens.begin(), options.stop_tokens.end(), token) != options.stop_tokens.end() || !go_on)
    {
      result.stopped = true;
      break;
    }
    if (i + 1 == options.max_new_tokens)
      break;  // no forward needed for a token that will not be followed
    out = model.forward({Segment::fromTokens({token})}, state, fo);
  }
  return result;
}

}  // namespace nn
}  // namespace dh_vlm
