// Model fingerprint: SHA-256 over a framed canonical stream (OpenSSL EVP).
#include "dh_vlm/model/fingerprint.h"

#include <cstdio>
#include <cstring>

#include <openssl/evp.h>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace model
{
namespace
{
EVP_MD_CTX* ctxOf(void* p)
{
  return static_cast<EVP_MD_CTX*>(p);
}

void appendLe(std::string& out, uint64_t v, int bytes)
{
  for (int i = 0; i < bytes; ++i)
    out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
}  // namespace

FingerprintBuilder::FingerprintBuilder() : ctx_(EVP_MD_CTX_new())
{
  if (!ctx_ || EVP_DigestInit_ex(ctxOf(ctx_), EVP_sha256(), nullptr) != 1)
    throw Error("", "fingerprint", "OpenSSL SHA-256 initialisation failed");
  const std::string version = "dh_vlm model fingerprint v1";
  frame('V', "version", version.data(), version.size());
}

FingerprintBuilder::~FingerprintBuilder()
{
  EVP_MD_CTX_free(ctxOf(ctx_));
}

void FingerprintBuilder::update(const void* data, size_t size)
{
  if (done_)
    throw Error("", "fingerprint", "builder used after hex()");
  if (size > 0 && EVP_DigestUpdate(ctxOf(ctx_), data, size) != 1)
    throw Error("", "fingerprint", "OpenSSL SHA-256 update failed");
}

void FingerprintBuilder::frame(char tag, const std::string& key, const void* data, size_t size)
{
  std::string head(1, tag);
  appendLe(head, key.size(), 8);
  head += key;
  appendLe(head, size, 8);
  update(head.data(), head.size());
  update(data, size);
}

void FingerprintBuilder::addText(const std::string& key, const std::string& value)
{
  frame('T', key, value.data(), value.size());
}

void FingerprintBuilder::addInt(const std::string& key, int64_t value)
{
  std::string b;
  appendLe(b, static_cast<uint64_t>(value), 8);
  frame('I', key, b.data(), b.size());
}

void FingerprintBuilder::addInts(const std::string& key, const std::vector<int64_t>& values)
{
  std::string b;
  for (int64_t v : values)
    appendLe(b, static_cast<uint64_t>(v), 8);
  frame('L', key, b.data(), b.size());
}

void FingerprintBuilder::addDouble(const std::string& key, double value)
{
  char text[64];
  std::snprintf(text, sizeof(text), "%.17g", value);
  frame('D', key, text, std::strlen(text));
}

void FingerprintBuilder::addTensor(const std::string& name, const torch::Tensor& t)
{
  if (!t.defined())
    throw Error("", name, "cannot fingerprint an undefined tensor");
  addInts(name + "#shape", t.sizes().vec());
  const torch::Tensor c = t.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  // Explicit little-endian bytes so that the digest does not depend on the host's order.
  std::string b;
  b.reserve(static_cast<size_t>(c.numel()) * 4);
  const float* p = c.data_ptr<float>();
  for (int64_t i = 0; i < c.numel(); ++i)
  {
    uint32_t bits;
    std::memcpy(&bits, p + i, 4);
    appendLe(b, bits, 4);
  }
  frame('F', name, b.data(), b.size());
}

std::string FingerprintBuilder::hex()
{
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  if (done_)
    throw Error("", "fingerprint", "hex() called twice");
  if (EVP_DigestFinal_ex(ctxOf(ctx_), digest, &n) != 1)
    throw Error("", "fingerprint", "OpenSSL SHA-256 finalisation failed");
  done_ = true;
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < n; ++i)
  {
    out.push_back(digits[digest[i] >> 4]);
    out.push_back(digits[digest[i] & 0xf]);
  }
  return out;
}

std::string modelFingerprint(const nn::ModelConfig& llm, const Hla& hla, const TemporalAggregator& temporal,
                             const std::map<std::string, std::string>& extra)
{
  FingerprintBuilder f;
  f.addInt("llm.hidden_size", llm.hidden_size);
  f.addInt("llm.num_hidden_layers", llm.num_hidden_layers);
  f.addInt("llm.num_attention_heads", llm.num_attention_heads);
  f.addInt("llm.num_key_value_heads", llm.num_key_value_heads);
  f.addInt("llm.intermediate_size", llm.intermediate_size);
  f.addInt("llm.vocab_size", llm.vocab_size);
  f.addDouble("llm.rope_theta", llm.rope_theta);
  f.addDouble("llm.rms_norm_eps", llm.rms_norm_eps);
  f.addInt("llm.tie_word_embeddings", llm.tie_word_embeddings ? 1 : 0);
  f.addInt("llm.max_position_embeddings", llm.max_position_embeddings);
  f.addInt("hla.hidden", hla.config().hidden);
  f.addInts("hla.layers", hla.config().layers);
  f.addInt("hla.num_latents", hla.config().num_latents);
  if (hla.config().kind == LatentKind::kMlp)
  {
    // The full method's fields stay exactly as they were, so its fingerprints do not change.
    f.addText("hla.kind", latentKindName(LatentKind::kMlp));
    for (const char* name : {"hla.mlp.fc1.weight", "hla.mlp.fc1.bias", "hla.mlp.fc2.weight", "hla.mlp.fc2.bias"})
      f.addTensor(name, hla.mlpWeight(name));
  }
  else
  {
    f.addTensor("hla.queries", hla.queries());
    f.addTensor("hla.layer_logits", hla.layerLogits());
  }
  f.addInt("temporal.hidden", temporal.config().hidden);
  f.addInt("temporal.window", temporal.config().window);
  f.addInt("temporal.max_age", temporal.config().max_age);
  f.addTensor("temporal.content_query", temporal.contentQuery());
  f.addTensor("temporal.age_bias", temporal.ageBias());
  for (const auto& [key, value] : extra)
    f.addText("extra." + key, value);
  return f.hex();
}

}  // namespace model
}  // namespace dh_vlm
