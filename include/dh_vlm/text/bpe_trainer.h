// Byte-level BPE trainer: counts the pre-tokenized words of a corpus (same NFC + Qwen2 split
// regex as the tokenizer), then merges the most frequent adjacent pair again and again with
// incremental pair-count updates, and writes a Hugging Face tokenizer.json in Qwen2's schema.
#pragma once

#include <cstdint>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

namespace dh_vlm
{
namespace text
{
struct BpeTrainerOptions
{
  // Total size: 256 byte tokens + merges + special tokens.
  int32_t vocab_size = 4096;
  // Pairs seen fewer times than this are never merged (training may stop below vocab_size).
  int64_t min_frequency = 2;
  // Added as special tokens after the merges, in this order; the corpus is split around them
  // so they are never learned as merges.
  std::vector<std::string> special_tokens = {"<|endoftext|>", "<|im_start|>", "<|im_end|>"};
  bool nfc = true;
};

struct BpeModel
{
  // Vocabulary spellings (byte-level strings) by id: 0..255 are the byte alphabet in code
  // point order, then one entry per new token from the merges.
  std::vector<std::string> vocab;
  // Merges in rank order, as ids into vocab.
  std::vector<std::pair<int32_t, int32_t>> merges;
  // Special tokens; token i gets id vocab.size() + i.
  std::vector<std::string> special_tokens;
  bool nfc = true;
};

class BpeTrainer
{
public:
  // Throws dh_vlm::Error (field "vocab_size", "special_tokens") on unusable options.
  explicit BpeTrainer(BpeTrainerOptions options);

  // Adds text to the word counts. Any bytes are fine: invalid UTF-8 bytes become words of
  // their own.
  void addText(const std::string& text);
  // Adds a whole file; throws dh_vlm::Error naming the file when it cannot be read.
  void addFile(const std::string& path);

  std::size_t distinctWords() const
  {
    return word_counts_.size();
  }
  int64_t totalWords() const
  {
    return total_words_;
  }

  // Learns the merges. Ties between equally frequent pairs go to the smaller (left id,
  // right id), so the result does not depend on hash order.
  BpeModel train() const;

private:
  BpeTrainerOptions options_;
  std::unordered_map<std::string, int64_t> word_counts_;  // raw bytes of each pre-token
  int64_t total_words_ = 0;
};

// tokenizer.json text (Qwen2 schema: NFC normalizer, Split + ByteLevel pre-tokenizer,
// ByteLevel decoder, BPE model with "LEFT RIGHT" merges, special added tokens).
std::string bpeModelToTokenizerJson(const BpeModel& model);
// Writes it; throws dh_vlm::Error naming the path when the file cannot be written.
void writeTokenizerJson(const BpeModel& model, const std::string& path);

}  // namespace text
}  // namespace dh_vlm
