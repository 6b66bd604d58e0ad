// Model fingerprint of the infrastructure model: SHA-256 (OpenSSL libcrypto) over a canonical
// byte stream of its configuration, its layer set and its HLA and G weights, as a lower-case
// hex string (64 characters). It travels in every LatentGuidance; the ego stores the one it
// was trained with and rejects guidance carrying another. Backbone weights are not hashed
// (15 GB for the 7B model); a caller that wants them covered adds a digest of them as text.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/model/hla.h"
#include "dh_vlm/model/temporal_aggregator.h"
#include "dh_vlm/nn/model_config.h"

namespace dh_vlm
{
namespace model
{
// Incremental canonical hashing: every item is framed (tag, length, bytes), so that no two
// different item sequences give the same stream.
class FingerprintBuilder
{
public:
  FingerprintBuilder();
  ~FingerprintBuilder();
  FingerprintBuilder(const FingerprintBuilder&) = delete;
  FingerprintBuilder& operator=(const FingerprintBuilder&) = delete;

  void addText(const std::string& key, const std::string& value);
  void addInt(const std::string& key, int64_t value);
  void addInts(const std::string& key, const std::vector<int64_t>& values);
  // Doubles as their shortest round-trip decimal text (%.17g).
  void addDouble(const std::string& key, double value);
  // Name, shape and the float32 little-endian values of t (converted, made contiguous).
  void addTensor(const std::string& name, const torch::Tensor& t);
  // The hex digest; the builder cannot be used afterwards.
  std::string hex();

private:
  void update(const void* data, size_t size);
  void frame(char tag, const std::string& key, const void* data, size_t size);
  void* ctx_;  // EVP_MD_CTX
  bool done_ = false;
};

// Fingerprint over the LLM config (every field but `name` and `weights`, which do not change
// the numbers), the HLA config (layers, M, H), the G config, every HLA and G weight, and the
// caller's extra key/value pairs (e.g. the prompt layout version, a backbone digest).
std::string modelFingerprint(const nn::ModelConfig& llm, const Hla& hla, const TemporalAggregator& temporal,
                             const std::map<std::string, std::string>& extra = {});

}  // namespace model
}  // namespace dh_vlm
