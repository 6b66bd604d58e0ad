// BPE trainer: hand-counted first merges and tie-breaking, equality with a naive trainer that
// recounts every pair each step, special tokens kept out of the merges, and the written
// tokenizer.json reloading into a Tokenizer that round trips.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <fstream>
#include <map>
#include <random>

#include "dh_vlm/common/error.h"
#include "dh_vlm/text/bpe_trainer.h"
#include "dh_vlm/text/tokenizer.h"
#include "dh_vlm/text/tokenizer_text.h"

namespace
{
using dh_vlm::Error;
using dh_vlm::text::BpeModel;
using dh_vlm::text::BpeTrainer;
using dh_vlm::text::BpeTrainerOptions;
using dh_vlm::text::Tokenizer;
using Merges = std::vector<std::pair<std::string, std::string>>;

const std::string kSpace = "\xC4\xA0";  // 'Ġ', the byte-level spelling of ' '

Merges mergeStrings(const BpeModel& model)
{
  Merges out;
  for (const auto& m : model.merges)
    out.emplace_back(model.vocab[m.first], model.vocab[m.second]);
  return out;
}

BpeModel trainOn(const std::string& text, int32_t vocab_size, int64_t min_frequency)
{
  BpeTrainerOptions options;
  options.vocab_size = vocab_size;
  options.min_frequency = min_frequency;
  BpeTrainer trainer(options);
  trainer.addText(text);
  return trainer.train();
}

TEST(BpeTrainer, HandCountedMerges)
{
  // Words "abab", " abab", " cd". Pair counts: (a,b) 4, (b,a) 2, (Ġ,a) 1, (Ġ,c) 1, (c,d) 1.
  // After "a b": (ab,ab) 2, the rest 1.
  const BpeModel model = trainOn("abab abab cd", 1000, 2);
  EXPECT_EQ(mergeStrings(model), (Merges{{"a", "b"}, {"ab", "ab"}}));
  ASSERT_EQ(model.vocab.size(), 258u);
  EXPECT_EQ(model.vocab[256], "ab");
  EXPECT_EQ(model.vocab[257], "abab");

  // With min_frequency 1 the count-1 pairs follow, ties broken by the smaller (left id,
  // right id): c = 66, Ġ = 220, abab = 257, cd = 258.
  const BpeModel all = trainOn("abab abab cd", 1000, 1);
  EXPECT_EQ(mergeStrings(all), (Merges{{"a", "b"}, {"ab", "ab"}, {"c", "d"}, {kSpace, "abab"}, {kSpace, "cd"}}));
}

TEST(BpeTrainer, VocabSizeLimitsMerges)
{
  // 256 bytes + 1 merge + 3 special tokens.
  const BpeModel model = trainOn("abab abab cd", 260, 1);
  EXPECT_EQ(mergeStrings(model), (Merges{{"a", "b"}}));
  EXPECT_EQ(model.special_tokens, (std::vector<std::string>{"<|endoftext|>", "<|im_start|>", "<|im_end|>"}));
}

TEST(BpeTrainer, SpecialTokensAreNotLearned)
{
  // Without splitting around them, "<|im_end|>" would be the most frequent word.
  const BpeModel model = trainOn("x<|im_end|>x<|im_end|>y<|im_end|><|im_end|>", 1000, 1);
  EXPECT_TRUE(model.merges.empty());
}

// Naive trainer: recounts all pairs over all words before every merge.
Merges naiveTrain(const std::map<std::string, int64_t>& word_counts, std::size_t merges_wanted, int64_t min_frequency)
{
  std::map<std::string, int32_t> id_of;
  std::vector<std::string> spelling;
  std::vector<std::pair<uint32_t, int>> order;
  for (int b = 0; b < 256; ++b)
    order.emplace_back(dh_vlm::text::byteToCodepoint()[b], b);
  std::sort(order.begin(), order.end());
  for (const auto& o : order)
  {
    id_of[dh_vlm::text::byteToUnicode()[o.second]] = static_cast<int32_t>(spelling.size());
    spelling.push_back(dh_vlm::text::byteToUnicode()[o.second]);
  }
  std::vector<std::pair<std::vector<int32_t>, int64_t>> words;
  for (const auto& wc : word_counts)
  {
    std::vector<int32_t> ids;
    for (unsigned char c : wc.first)
      ids.push_back(id_of[dh_vlm::text::byteToUnicode()[c]]);
    words.emplace_back(ids, wc.second);
  }
  Merges merges;
  while (merges.size() < merges_wanted)
  {
    std::map<std::pair<int32_t, int32_t>, int64_t> counts;
    for (const auto& w : words)
      for (std::size_t i = 0; i + 1 < w.first.size(); ++i)
        counts[{w.first[i], w.first[i + 1]}] += w.second;
    std::pair<int32_t, int32_t> best{-1, -1};
    int64_t best_count = 0;
    for (const auto& c : counts)  // map order = ascending pair, so '>' keeps the smallest on ties
      if (c.second > best_count)
      {
        best_count = c.second;
        best = c.first;
      }
    if (best_count < min_frequency || best.first < 0)
      break;
    const std::string merged = spelling[best.first] + spelling[best.second];
    if (!id_of.count(merged))
    {
      id_of[merged] = static_cast<int32_t>(spelling.size());
      spelling.push_back(merged);
    }
    const int32_t c = id_of[merged];
    merges.emplace_back(spelling[best.first], spelling[best.second]);
    for (auto& w : words)
    {
      std::vector<int32_t> next;
      for (std::size_t i = 0; i < w.first.size(); ++i)
      {
        if (i + 1 < w.first.size() && w.first[i] == best.first && w.first[i + 1] == best.second)
        {
          next.push_back(c);
          ++i;
        }
        else
        {
          next.push_back(w.first[i]);
        }
      }
      w.first.swap(next);
    }
  }
  return merges;
}

std::string syntheticCorpus(unsigned seed, int sentences)
{
  const std::vector<std::string> words = {"the",
                                          "vehicle",
                                          "turns",
                                          "left",
                                          "right",
                                          "at",
                                          "intersection",
                                          "lane",
                                          "keeps",
                                          "slows",
                                          "down",
                                          "stops",
                                          "for",
                                          "a",
                                          "red",
                                          "light",
                                          "pedestrian",
                                          "crossing",
                                          "roadside",
                                          "unit",
                                          "sends",
                                          "latent",
                                          "guidance",
                                          "to",
                                          "ego",
                                          "car",
                                          "meters",
                                          "ahead",
                                          "truck",
                                          "bus",
                                          "caf\xC3\xA9",
                                          "stra\xC3\x9F"
                                          "e",
                                          "\xE8\xBD\xA6\xE8\xBE\x86",
                                          "\xF0\x9F\x9A\x97",
                                          "I'm",
                                          "it's",
                                          "won't"};
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(words.size()) - 1);
  std::uniform_int_distribution<int> len(3, 12);
  std::uniform_int_distribution<int> num(0, 999);
  // Made-up words from syllables give enough distinct pairs for a few hundred merges.
  const std::vector<std::string> syllables = {"ka",  "ro", "mi", "sen", "tor", "al", "ve", "qu", "ix", "pe",
                                              "dra", "lu", "on", "st",  "ch",  "be", "ny", "ze", "go", "ph"};
  std::uniform_int_distribution<int> syllable(0, static_cast<int>(syllables.size()) - 1);
  std::uniform_int_distribution<int> syllable_count(1, 4);
  std::uniform_int_distribution<int> coin(0, 2);
  std::string text;
  for (int s = 0; s < sentences; ++s)
  {
    const int n = len(rng);
    for (int i = 0; i < n; ++i)
    {
      std::string word;
      if (coin(rng) == 0)
        for (int k = syllable_count(rng); k > 0; --k)
          word += syllables[syllable(rng)];
      else
        word = words[pick(rng)];
      text += (i ? " " : "") + word;
    }
    text += " " + std::to_string(num(rng)) + " m.\n";
    if (s % 7 == 6)
      text += "\n";
  }
  return text;
}

TEST(BpeTrainer, MatchesNaiveTrainer)
{
  const std::string corpus = syntheticCorpus(11, 400);
  BpeTrainerOptions options;
  options.vocab_size = 256 + 3 + 300;
  options.min_frequency = 2;
  BpeTrainer trainer(options);
  trainer.addText(corpus);
  const BpeModel model = trainer.train();

  // Independent word counts: same splitter and normalizer, counted here.
  const dh_vlm::text::RegexSplitter splitter(dh_vlm::text::kQwen2SplitPattern, "", "");
  std::map<std::string, int64_t> counts;
  for (const std::string& piece : splitter.split(dh_vlm::text::nfcNormalize(corpus)))
    ++counts[piece];
  EXPECT_EQ(trainer.distinctWords(), counts.size());
  const Merges expected = naiveTrain(counts, 300, 2);
  EXPECT_EQ(mergeStrings(model), expected);
  EXPECT_EQ(model.merges.size(), 300u);
}

TEST(BpeTrainer, WrittenFileReloadsAndRoundTrips)
{
  const std::string corpus = syntheticCorpus(5, 300);
  const std::string corpus_path = testing::TempDir() + "/corpus.txt";
  std::ofstream(corpus_path, std::ios::binary) << corpus;
  BpeTrainerOptions options;
  options.vocab_size = 512;
  options.special_tokens.push_back("<|vision_pad|>");
  BpeTrainer trainer(options);
  trainer.addFile(corpus_path);
  const BpeModel model = trainer.train();
  const std::string path = testing::TempDir() + "/trained_tokenizer.json";
  dh_vlm::text::writeTokenizerJson(model, path);

  const Tokenizer tok = Tokenizer::fromFile(path);
  EXPECT_EQ(tok.vocabSize(), 512);
  EXPECT_EQ(tok.mergeCount(), model.merges.size());
  EXPECT_TRUE(tok.normalizesNfc());
  EXPECT_EQ(tok.tokenToId("<|endoftext|>"), static_cast<int32_t>(model.vocab.size()));
  EXPECT_EQ(tok.tokenToId("<|im_start|>"), static_cast<int32_t>(model.vocab.size()) + 1);
  EXPECT_EQ(tok.tokenToId("<|vision_pad|>"), 511);
  EXPECT_TRUE(tok.isSpecial(511));

  const std::vector<int32_t> ids = tok.encode(corpus);
  EXPECT_EQ(tok.decode(ids), corpus);
  EXPECT_LT(ids.size() * 3, corpus.size());  // merges learned on this text compress it

  const std::string other = "<|im_start|>user\nUnseen: \xE2\x82\xAC 12 \xF0\x9F\x98\x80 \xFF\xFE x<|im_end|>\n";
  EXPECT_EQ(tok.decode(tok.encode(other)), other);
  EXPECT_EQ(tok.encode(other).front(), tok.tokenToId("<|im_start|>"));

  // The document has Qwen2's schema.
  std::ifstream in(path);
  const nlohmann::json doc = nlohmann::json::parse(in);
  EXPECT_EQ(doc["model"]["type"], "BPE");
  EXPECT_EQ(doc["normalizer"]["type"], "NFC");
  EXPECT_EQ(doc["pre_tokenizer"]["pretokenizers"][0]["pattern"]["Regex"], dh_vlm::text::kQwen2SplitPattern);
  EXPECT_EQ(doc["pre_tokenizer"]["pretokenizers"][0]["behavior"], "Isolated");
  EXPECT_EQ(doc["pre_tokenizer"]["pretokenizers"][1]["use_regex"], false);
  EXPECT_EQ(doc["decoder"]["type"], "ByteLevel");
  EXPECT_EQ(doc["model"]["merges"][0], model.vocab[model.merges[0].first] + " " + model.vocab[model.merges[0].second]);
  EXPECT_EQ(doc["added_tokens"].size(), 4u);
}

TEST(BpeTrainer, Deterministic)
{
  const std::string corpus = syntheticCorpus(2, 200);
  EXPECT_EQ(dh_vlm::text::bpeModelToTokenizerJson(trainOn(corpus, 400, 2)),
            dh_vlm::text::bpeModelToTokenizerJson(trainOn(corpus, 400, 2)));
}

TEST(BpeTrainer, Errors)
{
  BpeTrainerOptions options;
  options.vocab_size = 200;
  try
  {
    BpeTrainer trainer(options);
    FAIL() << "no exception";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "vocab_size");
  }
  options.vocab_size = 300;
  options.special_tokens = {"<a>", "<a>"};
  try
  {
    BpeTrainer trainer(options);
    FAIL() << "no exception";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "special_tokens[1]");
  }
  BpeTrainer trainer{BpeTrainerOptions{}};
  try
  {
    trainer.addFile("/nonexistent/corpus.txt");
    FAIL() << "no exception";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), "/nonexistent/corpus.txt");
  }
  try
  {
    dh_vlm::text::writeTokenizerJson(trainer.train(), "/nonexistent/dir/tokenizer.json");
    FAIL() << "no exception";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), "/nonexistent/dir/tokenizer.json");
  }
}

}  // namespace
