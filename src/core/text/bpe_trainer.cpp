// Byte-level BPE training (word counting, incremental pair-count merges) and tokenizer.json
// writing in Qwen2's schema.
#include "dh_vlm/text/bpe_trainer.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <fstream>
#include <queue>
#include <set>
#include <sstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/text/tokenizer_text.h"

namespace dh_vlm
{
namespace text
{
namespace
{
uint64_t pairKey(int32_t left, int32_t right)
{
  return (static_cast<uint64_t>(static_cast<uint32_t>(left)) << 32) | static_cast<uint32_t>(right);
}
int32_t leftOf(uint64_t key)
{
  return static_cast<int32_t>(key >> 32);
}
int32_t rightOf(uint64_t key)
{
  return static_cast<int32_t>(key & 0xFFFFFFFFu);
}
}  // namespace

BpeTrainer::BpeTrainer(BpeTrainerOptions options) : options_(std::move(options))
{
  std::set<std::string> seen;
  for (std::size_t i = 0; i < options_.special_tokens.size(); ++i)
  {
    const std::string& token = options_.special_tokens[i];
    const std::string field = "special_tokens[" + std::to_string(i) + "]";
    if (token.empty())
      throw Error("", field, "empty special token");
    if (!seen.insert(token).second)
      throw Error("", field, "duplicate special token '" + token + "'");
  }
  const int64_t minimum = 256 + static_cast<int64_t>(options_.special_tokens.size());
  if (options_.vocab_size < minimum)
    throw Error("", "vocab_size",
                std::to_string(options_.vocab_size) + " is below the 256 byte tokens plus " +
                    std::to_string(options_.special_tokens.size()) + " special tokens");
  if (options_.min_frequency < 1)
    throw Error("", "min_frequency", "must be at least 1");
}

void BpeTrainer::addText(const std::string& text)
{
  const RegexSplitter splitter(kQwen2SplitPattern, "", "split pattern");
  const LiteralMatcher specials(options_.special_tokens);
  auto count = [&](const std::string& segment)
  {
    if (segment.empty())
      return;
    for (const std::string& piece : splitter.split(options_.nfc ? nfcNormalize(segment) : segment))
    {
      ++word_counts_[piece];
      ++total_words_;
    }
  };
  std::size_t last = 0;
  for (const LiteralMatcher::Match& m : specials.findAll(text))
  {
    count(text.substr(last, m.begin - last));
    last = m.begin + m.length;
  }
  count(text.substr(last));
}

void BpeTrainer::addFile(const std::string& path)
{
  std::ifstream in(path, std::ios::binary);
  if (!in)
    throw Error(path, "", "cannot open corpus file");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad())
    throw Error(path, "", "read error");
  addText(text.str());
}

BpeModel BpeTrainer::train() const
{
  BpeModel model;
  model.special_tokens = options_.special_tokens;
  model.nfc = options_.nfc;

  // Byte alphabet in code point order, which is the order Hugging Face's trainer and the
  // GPT-2/Qwen2 vocabularies give it.
  std::vector<int> bytes_by_codepoint(256);
  for (int b = 0; b < 256; ++b)
    bytes_by_codepoint[b] = b;
  std::sort(bytes_by_codepoint.begin(), bytes_by_codepoint.end(),
            [](int a, int b) { return byteToCodepoint()[a] < byteToCodepoint()[b]; });
  std::array<int32_t, 256> byte_id{};
  std::unordered_map<std::string, int32_t> id_of;
  for (int i = 0; i < 256; ++i)
  {
    const int b = bytes_by_codepoint[i];
    byte_id[b] = i;
    model.vocab.push_back(byteToUnicode()[b]);
    id_of[model.vocab.back()] = i;
  }

  // Words sorted by their bytes so that nothing below depends on hash order.
  std::vector<std::pair<std::string, int64_t>> sorted(word_counts_.begin(), word_counts_.end());
  std::sort(sorted.begin(), sorted.end());
  std::vector<std::vector<int32_t>> words(sorted.size());
  std::vector<int64_t> counts(sorted.size());
  for (std::size_t w = 0; w < sorted.size(); ++w)
  {
    counts[w] = sorted[w].second;
    for (unsigned char c : sorted[w].first)
      words[w].push_back(byte_id[c]);
  }

  std::unordered_map<uint64_t, int64_t> pair_count;
  std::unordered_map<uint64_t, std::vector<uint32_t>> where;  // words that (may) hold the pair
  for (std::size_t w = 0; w < words.size(); ++w)
  {
    for (std::size_t i = 0; i + 1 < words[w].size(); ++i)
    {
      const uint64_t key = pairKey(words[w][i], words[w][i + 1]);
      pair_count[key] += counts[w];
      auto& list = where[key];
      if (list.empty() || list.back() != w)
        list.push_back(static_cast<uint32_t>(w));
    }
  }

  // Max-heap on (count, then smaller key); entries go stale when counts change and are
  // checked against pair_count when popped.
  struct Entry
  {
    int64_t count;
    uint64_t key;
    bool operator<(const Entry& o) const
    {
      return count != o.count ? count < o.count : key > o.key;
    }
  };
  std::priority_queue<Entry> heap;
  for (const auto& kv : pair_count)
    heap.push({kv.second, kv.first});

  std::vector<int32_t> stamp(words.size(), -1);
  const auto limit = static_cast<std::size_t>(options_.vocab_size) - options_.special_tokens.size();
  int32_t merge_index = 0;
  while (model.vocab.size() < limit && !heap.empty())
  {
    const Entry top = heap.top();
    heap.pop();
    auto current = pair_count.find(top.key);
    if (current == pair_count.end() || current->second != top.count)
      continue;
    if (top.count < options_.min_frequency)
      break;
    const int32_t a = leftOf(top.key);
    const int32_t b = rightOf(top.key);
    const std::string merged_text = model.vocab[a] + model.vocab[b];
    int32_t c;
    auto existing = id_of.find(merged_text);
    if (existing != id_of.end())
    {
      c = existing->second;  // the same string reached by another pair keeps its id
    }
    else
    {
      c = static_cast<int32_t>(model.vocab.size());
      model.vocab.push_back(merged_text);
      id_of[merged_text] = c;
    }
    model.merges.emplace_back(a, b);

    std::unordered_map<uint64_t, int64_t> delta;
    std::vector<uint32_t> affected = std::move(where[top.key]);
    where.erase(top.key);
    for (uint32_t w : affected)
    {
      if (stamp[w] == merge_index)
        continue;
      stamp[w] = merge_index;
      std::vector<int32_t>& word = words[w];
      bool holds = false;
      for (std::size_t i = 0; i + 1 < word.size() && !holds; ++i)
        holds = word[i] == a && word[i + 1] == b;
      if (!holds)
        continue;
      for (std::size_t i = 0; i + 1 < word.size(); ++i)
        delta[pairKey(word[i], word[i + 1])] -= counts[w];
      std::vector<int32_t> next;
      next.reserve(word.size());
      for (std::size_t i = 0; i < word.size(); ++i)
      {
        if (i + 1 < word.size() && word[i] == a && word[i + 1] == b)
        {
          next.push_back(c);
          ++i;
        }
        else
        {
          next.push_back(word[i]);
        }
      }
      for (std::size_t i = 0; i + 1 < next.size(); ++i)
      {
        const uint64_t key = pairKey(next[i], next[i + 1]);
        delta[key] += counts[w];
        // Pairs without the new token were in the word before, so it is already listed.
        if (next[i] == c || next[i + 1] == c)
        {
          auto& list = where[key];
          if (list.empty() || list.back() != w)
            list.push_back(w);
        }
      }
      word.swap(next);
    }
    for (const auto& kv : delta)
    {
      if (kv.second == 0)
        continue;
      int64_t& value = pair_count[kv.first];
      value += kv.second;
      if (value <= 0)
        pair_count.erase(kv.first);
      else
        heap.push({value, kv.first});
    }
    ++merge_index;
  }
  return model;
}

std::string bpeModelToTokenizerJson(const BpeModel& model)
{
  using Json = nlohmann::ordered_json;
  Json added = Json::array();
  for (std::size_t i = 0; i < model.special_tokens.size(); ++i)
  {
    added.push_back({{"id", model.vocab.size() + i},
                     {"content", model.special_tokens[i]},
                     {"single_word", false},
                     {"lstrip", false},
                     {"rstrip", false},
                     {"normalized", false},
                     {"special", true}});
  }
  const Json byte_level = {
      {"type", "ByteLevel"}, {"add_prefix_space", false}, {"trim_offsets", false}, {"use_regex", false}};
  // Appended directly: ordered_json's operator[] searches linearly, quadratic over a vocabulary.
  // The spellings are distinct, so no key repeats.
  Json vocab = Json::object();
  auto& entries = vocab.get_ref<Json::object_t&>();
  entries.reserve(model.vocab.size());
  for (std::size_t i = 0; i < model.vocab.size(); ++i)
    entries.push_back({model.vocab[i], Json(i)});
  Json merges = Json::array();
  for (const auto& m : model.merges)
    merges.push_back(model.vocab[m.first] + " " + model.vocab[m.second]);

  Json doc;
  doc["version"] = "1.0";
  doc["truncation"] = nullptr;
  doc["padding"] = nullptr;
  doc["added_tokens"] = added;
  doc["normalizer"] = model.nfc ? Json{{"type", "NFC"}} : Json(nullptr);
  doc["pre_tokenizer"] = {
      {"type", "Sequence"},
      {"pretokenizers",
       {{{"type", "Split"}, {"pattern", {{"Regex", kQwen2SplitPattern}}}, {"behavior", "Isolated"}, {"invert", false}},
        byte_level}}};
  doc["post_processor"] = byte_level;
  doc["decoder"] = byte_level;
  doc["model"] = {{"type", "BPE"},
                  {"dropout", nullptr},
                  {"unk_token", nullptr},
                  {"continuing_subword_prefix", ""},
                  {"end_of_word_suffix", ""},
                  {"fuse_unk", false},
                  {"byte_fallback", false},
                  {"vocab", vocab},
                  {"merges", merges}};
  return doc.dump(2) + "\n";
}

void writeTokenizerJson(const BpeModel& model, const std::string& path)
{
  const std::string text = bpeModelToTokenizerJson(model);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out)
    throw Error(path, "", "cannot open for writing");
  out << text;
  out.close();
  if (!out)
    throw Error(path, "", "write failed");
}

}  // namespace text
}  // namespace dh_vlm
