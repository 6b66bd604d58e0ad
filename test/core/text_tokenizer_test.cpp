// Byte-level BPE tokenizer: GPT-2 byte alphabet, Qwen2 split regex on hand-computed cases, a
// handcrafted tokenizer.json with hand-computed ids (both merge forms), special tokens, NFC,
// round trips of random bytes (invalid UTF-8 included), the chat template, error paths, and
// the heap-based merge against a naive reference loop.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <thread>

#include "dh_vlm/common/error.h"
#include "dh_vlm/text/tokenizer.h"
#include "dh_vlm/text/tokenizer_text.h"

namespace
{
using dh_vlm::Error;
using dh_vlm::text::Tokenizer;
using Json = nlohmann::json;
using Ids = std::vector<int32_t>;

// Id of a byte's token when the vocabulary starts with the byte alphabet in code point order
// (as GPT-2's and Qwen2's do): '!'..'~' are 0..93, U+00A1..U+00AC 94..105, U+00AE..U+00FF
// 106..187, then the remapped bytes from 188 on.
int32_t asciiId(char c)
{
  return static_cast<int32_t>(c) - '!';
}

std::string tempPath(const std::string& name)
{
  return testing::TempDir() + "/" + name;
}

std::string writeFile(const std::string& name, const std::string& text)
{
  const std::string path = tempPath(name);
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

// Handcrafted tokenizer.json: 256 byte tokens, 8 merges, 3 special and 1 ordinary added token.
//   256 ll, 257 he, 258 hell, 259 Ġw, 260 or, 261 Ġwor, 262 hello, 263 el
Json handcraftedDoc(bool merges_as_pairs, bool nfc)
{
  Json vocab = Json::object();
  const auto& table = dh_vlm::text::byteToUnicode();
  std::vector<std::pair<uint32_t, int>> order;
  for (int b = 0; b < 256; ++b)
    order.emplace_back(dh_vlm::text::byteToCodepoint()[b], b);
  std::sort(order.begin(), order.end());
  for (int i = 0; i < 256; ++i)
    vocab[table[order[i].second]] = i;
  const std::vector<std::pair<std::string, std::string>> merges = {{"l", "l"},        {"h", "e"}, {"he", "ll"},
                                                                   {"\xC4\xA0", "w"}, {"o", "r"}, {"\xC4\xA0w", "or"},
                                                                   {"hell", "o"},     {"e", "l"}};
  Json merge_list = Json::array();
  int next = 256;
  for (const auto& m : merges)
  {
    vocab[m.first + m.second] = next++;
    if (merges_as_pairs)
      merge_list.push_back({m.first, m.second});
    else
      merge_list.push_back(m.first + " " + m.second);
  }
  Json doc;
  doc["added_tokens"] = {
      {{"id", 264}, {"content", "<|endoftext|>"}, {"special", true}},
      {{"id", 265}, {"content", "<|im_start|>"}, {"special", true}},
      {{"id", 266}, {"content", "<|im_end|>"}, {"special", true}},
      {{"id", 267}, {"content", "<tool>"}, {"special", false}},
  };
  doc["normalizer"] = nfc ? Json{{"type", "NFC"}} : Json(nullptr);
  doc["pre_tokenizer"] = {
      {"type", "Sequence"},
      {"pretokenizers",
       {{{"type", "Split"},
         {"pattern", {{"Regex", dh_vlm::text::kQwen2SplitPattern}}},
         {"behavior", "Isolated"},
         {"invert", false}},
        {{"type", "ByteLevel"}, {"add_prefix_space", false}, {"trim_offsets", false}, {"use_regex", false}}}}};
  doc["post_processor"] = nullptr;
  doc["decoder"] = {{"type", "ByteLevel"}};
  doc["model"] = {
      {"type", "BPE"}, {"dropout", nullptr}, {"unk_token", nullptr}, {"vocab", vocab}, {"merges", merge_list}};
  return doc;
}

Tokenizer load(const Json& doc, const std::string& name = "tokenizer.json")
{
  return Tokenizer::fromFile(writeFile(name, doc.dump()));
}

std::vector<std::string> qwenSplit(const std::string& text)
{
  static const dh_vlm::text::RegexSplitter splitter(dh_vlm::text::kQwen2SplitPattern, "", "");
  return splitter.split(text);
}

using Pieces = std::vector<std::string>;

TEST(ByteLevel, Gpt2Mapping)
{
  const auto& cp = dh_vlm::text::byteToCodepoint();
  std::set<uint32_t> distinct(cp.begin(), cp.end());
  EXPECT_EQ(distinct.size(), 256u);
  EXPECT_EQ(cp[0x20], 0x120u);  // 'Ġ'
  EXPECT_EQ(cp[0x0A], 0x10Au);  // 'Ċ'
  EXPECT_EQ(cp[0x00], 0x100u);  // 'Ā'
  EXPECT_EQ(cp[0x21], 0x21u);
  EXPECT_EQ(cp[0x7E], 0x7Eu);
  EXPECT_EQ(cp[0x7F], 0x121u);
  EXPECT_EQ(cp[0xA0], 0x142u);
  EXPECT_EQ(cp[0xA1], 0xA1u);
  EXPECT_EQ(cp[0xAD], 0x143u);  // the last remapped byte
  EXPECT_EQ(cp[0xFF], 0xFFu);
  EXPECT_EQ(*distinct.rbegin(), 0x143u);
  EXPECT_EQ(dh_vlm::text::byteToUnicode()[0x20], "\xC4\xA0");
  EXPECT_EQ(dh_vlm::text::byteToUnicode()[0x0A], "\xC4\x8A");
  EXPECT_EQ(dh_vlm::text::bytesToByteLevel("a b\n"),
            "a\xC4\xA0"
            "b\xC4\x8A");

  std::string all;
  for (int b = 0; b < 256; ++b)
    all.push_back(static_cast<char>(b));
  std::string back;
  ASSERT_TRUE(dh_vlm::text::byteLevelToBytes(dh_vlm::text::bytesToByteLevel(all), &back));
  EXPECT_EQ(back, all);
  EXPECT_FALSE(dh_vlm::text::byteLevelToBytes(" ", &back));             // raw space is not in the alphabet
  EXPECT_FALSE(dh_vlm::text::byteLevelToBytes("\xE4\xBD\xA0", &back));  // '你'
}

TEST(ByteLevel, VocabularyIdsMatchGpt2)
{
  // GPT-2's published vocabulary has "!" = 0, "Ċ" = 198, "Ġ" = 220, "d" = 67, "l" = 75.
  const Tokenizer tok = load(handcraftedDoc(false, false));
  EXPECT_EQ(tok.tokenToId("!"), 0);
  EXPECT_EQ(tok.tokenToId("\xC4\x8A"), 198);
  EXPECT_EQ(tok.tokenToId("\xC4\xA0"), 220);
  EXPECT_EQ(tok.tokenToId("d"), 67);
  EXPECT_EQ(tok.tokenToId("l"), 75);
  EXPECT_EQ(tok.tokenToId("not a token"), -1);
  EXPECT_EQ(tok.vocabSize(), 268);
  EXPECT_EQ(tok.mergeCount(), 8u);
}

TEST(Utf8, SplitsInvalidBytesOut)
{
  using dh_vlm::text::splitValidUtf8;
  auto texts = [](const std::string& s)
  {
    Pieces out;
    for (const auto& p : splitValidUtf8(s))
      out.push_back((p.valid ? "+" : "-") + p.text);
    return out;
  };
  EXPECT_EQ(texts("ab\xFF"
                  "cd"),
            (Pieces{"+ab", "-\xFF", "+cd"}));
  EXPECT_EQ(texts("\xE4\xBD"), (Pieces{"-\xE4", "-\xBD"}));                            // truncated '你'
  EXPECT_EQ(texts("\xC0\xAF"), (Pieces{"-\xC0", "-\xAF"}));                            // overlong '/'
  EXPECT_EQ(texts("\xED\xA0\x80"), (Pieces{"-\xED", "-\xA0", "-\x80"}));               // surrogate U+D800
  EXPECT_EQ(texts("\xF4\x90\x80\x80"), (Pieces{"-\xF4", "-\x90", "-\x80", "-\x80"}));  // > U+10FFFF
  EXPECT_EQ(texts("\xF0\x9F\x98\x80!"), (Pieces{"+\xF0\x9F\x98\x80!"}));               // U+1F600
  EXPECT_TRUE(texts("").empty());
}

TEST(Qwen2Regex, Contractions)
{
  EXPECT_EQ(qwenSplit("I'm don't HE'LL"), (Pieces{"I", "'m", " don", "'t", " HE", "'LL"}));
}

TEST(Qwen2Regex, NumbersAreSingleDigits)
{
  EXPECT_EQ(qwenSplit("abc 12345"), (Pieces{"abc", " ", "1", "2", "3", "4", "5"}));
  EXPECT_EQ(qwenSplit("x2y"), (Pieces{"x", "2", "y"}));
  // Non-ASCII digits are \p{N} too (Arabic-Indic 3, 4).
  EXPECT_EQ(qwenSplit("\xD9\xA3\xD9\xA4"), (Pieces{"\xD9\xA3", "\xD9\xA4"}));
}

TEST(Qwen2Regex, UnicodeLetters)
{
  EXPECT_EQ(qwenSplit("h\xC3\xA9llo w\xC3\xB6rld"), (Pieces{"h\xC3\xA9llo", " w\xC3\xB6rld"}));
  // "你好，世界": the full-width comma (Po) is the optional non-letter before "世界".
  EXPECT_EQ(qwenSplit("\xE4\xBD\xA0\xE5\xA5\xBD\xEF\xBC\x8C\xE4\xB8\x96\xE7\x95\x8C"),
            (Pieces{"\xE4\xBD\xA0\xE5\xA5\xBD", "\xEF\xBC\x8C\xE4\xB8\x96\xE7\x95\x8C"}));
  // Greek capitals are letters like any other.
  EXPECT_EQ(qwenSplit("\xCE\x91\xCE\x92\xCE\x93"), (Pieces{"\xCE\x91\xCE\x92\xCE\x93"}));
}

TEST(Qwen2Regex, EmojiAndPunctuation)
{
  // "hi 👋🏽!!": emoji, skin tone modifier and '!' are all neither letter, digit nor space.
  EXPECT_EQ(qwenSplit("hi \xF0\x9F\x91\x8B\xF0\x9F\x8F\xBD!!"), (Pieces{"hi", " \xF0\x9F\x91\x8B\xF0\x9F\x8F\xBD!!"}));
  EXPECT_EQ(qwenSplit("a.\n\nb"), (Pieces{"a", ".\n\n", "b"}));
}

TEST(Qwen2Regex, NewlinesAndWhitespaceRuns)
{
  EXPECT_EQ(qwenSplit("a\n\n  b   \n"), (Pieces{"a", "\n\n", " ", " b", "   \n"}));
  EXPECT_EQ(qwenSplit("a\r\n"), (Pieces{"a", "\r\n"}));
  EXPECT_EQ(qwenSplit("a   "), (Pieces{"a", "   "}));
  EXPECT_EQ(qwenSplit("\t\tx"), (Pieces{"\t", "\tx"}));
}

TEST(Qwen2Regex, InvalidBytesAreTheirOwnPieces)
{
  EXPECT_EQ(qwenSplit("ab\xFF"
                      "cd ef"),
            (Pieces{"ab", "\xFF", "cd", " ef"}));
}

TEST(Qwen2Regex, BadPatternNamesField)
{
  try
  {
    dh_vlm::text::RegexSplitter("(\\p{L}", "cfg.json", "pattern.Regex");
    FAIL() << "no exception";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), "cfg.json");
    EXPECT_EQ(e.field(), "pattern.Regex");
  }
}

TEST(Tokenizer, HandComputedIdsBothMergeForms)
{
  for (bool pairs : {false, true})
  {
    const Tokenizer tok = load(handcraftedDoc(pairs, false));
    // "hello" -> ll, he, hell, hello; " world" -> Ġw, or, Ġwor, then l, d.
    EXPECT_EQ(tok.encode("hello world"), (Ids{262, 261, asciiId('l'), asciiId('d')})) << pairs;
    // Equal ranks resolve leftmost first: "lll" -> "ll" "l".
    EXPECT_EQ(tok.encode("lll"), (Ids{256, asciiId('l')}));
    // Rank beats position: in "ell", "l l" (rank 0) wins over "e l" (rank 7).
    EXPECT_EQ(tok.encode("ell"), (Ids{asciiId('e'), 256}));
    EXPECT_EQ(tok.encode("hel"), (Ids{257, asciiId('l')}));
    EXPECT_EQ(tok.encode("el"), (Ids{263}));
    EXPECT_EQ(tok.encode(""), Ids{});
    EXPECT_EQ(tok.decode({262, 261, 75, 67}), "hello world");
  }
}

TEST(Tokenizer, SpecialAndAddedTokens)
{
  const Tokenizer tok = load(handcraftedDoc(false, false));
  // "user", "\n", "hi" between the specials; '\n' is "Ċ" = 198.
  const Ids expected{265, asciiId('u'), asciiId('s'), asciiId('e'), asciiId('r'), 198, asciiId('h'), asciiId('i'), 266};
  EXPECT_EQ(tok.encode("<|im_start|>user\nhi<|im_end|>"), expected);
  EXPECT_EQ(tok.decode(expected), "<|im_start|>user\nhi<|im_end|>");
  EXPECT_EQ(tok.decode(expected, true), "user\nhi");
  EXPECT_TRUE(tok.isSpecial(265));
  EXPECT_FALSE(tok.isSpecial(267));
  EXPECT_FALSE(tok.isSpecial(262));
  EXPECT_EQ(tok.tokenToId("<|im_end|>"), 266);
  EXPECT_EQ(tok.idToToken(266), "<|im_end|>");
  EXPECT_EQ(tok.idToToken(262), "hello");

  // Without parse_special the text of special tokens is ordinary text; "<tool>" is a
  // non-special added token and is matched either way.
  const Ids plain = tok.encode("<|im_start|>hello<tool>", false);
  EXPECT_EQ(std::count(plain.begin(), plain.end(), 265), 0);
  ASSERT_FALSE(plain.empty());
  EXPECT_EQ(plain.back(), 267);
  EXPECT_EQ(tok.decode(plain), "<|im_start|>hello<tool>");
  EXPECT_EQ(tok.encode("hello<tool>"), (Ids{262, 267}));
  // Adjacent special tokens.
  EXPECT_EQ(tok.encode("<|endoftext|><|endoftext|>"), (Ids{264, 264}));
}

TEST(Tokenizer, DecodeUnknownIdNamesIndex)
{
  const Tokenizer tok = load(handcraftedDoc(false, false));
  try
  {
    tok.decode({1, 5000});
    FAIL() << "no exception";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "ids[1]");
  }
  EXPECT_THROW(tok.decode({-1}), Error);
  EXPECT_THROW(tok.idToToken(268), Error);
}

TEST(Tokenizer, NfcNormalization)
{
  using dh_vlm::text::nfcNormalize;
  EXPECT_EQ(nfcNormalize("e\xCC\x81"), "\xC3\xA9");           // e + U+0301 -> é
  EXPECT_EQ(nfcNormalize("A\xCC\x8A"), "\xC3\x85");           // A + U+030A -> Å
  EXPECT_EQ(nfcNormalize("\xE2\x84\xAB"), "\xC3\x85");        // Angstrom sign U+212B -> Å
  EXPECT_EQ(nfcNormalize("e\xFF\xCC\x81"), "e\xFF\xCC\x81");  // an invalid byte separates them
  EXPECT_EQ(nfcNormalize("\xEF\xAC\x81"), "\xEF\xAC\x81");    // 'ﬁ' ligature: NFKC would change it, NFC not

  const Tokenizer nfc = load(handcraftedDoc(false, true));
  const Tokenizer raw = load(handcraftedDoc(false, false));
  EXPECT_TRUE(nfc.normalizesNfc());
  EXPECT_FALSE(raw.normalizesNfc());
  EXPECT_EQ(nfc.decode(nfc.encode("cafe\xCC\x81")), "caf\xC3\xA9");
  EXPECT_EQ(raw.decode(raw.encode("cafe\xCC\x81")), "cafe\xCC\x81");
  EXPECT_EQ(nfc.encode("cafe\xCC\x81"), nfc.encode("caf\xC3\xA9"));
  EXPECT_EQ(nfc.preTokenize("x<|im_end|>e\xCC\x81"), (Pieces{"x", "<|im_end|>", "\xC3\xA9"}));
}

// Random byte strings mixing ASCII, multi-byte characters, emoji and invalid bytes.
std::string randomText(std::mt19937& rng)
{
  static const std::vector<std::string> atoms = {"a",
                                                 "e",
                                                 "l",
                                                 "h",
                                                 "o",
                                                 " ",
                                                 "  ",
                                                 "\n",
                                                 "\r\n",
                                                 "\t",
                                                 "'s",
                                                 "'LL",
                                                 "7",
                                                 "42",
                                                 ".",
                                                 "!?",
                                                 "\xC3\xA9",
                                                 "\xC3\xB6",
                                                 "\xE4\xBD\xA0",
                                                 "\xE5\xA5\xBD",
                                                 "\xF0\x9F\x91\x8B",
                                                 "\xF0\x9F\x8F\xBD",
                                                 "\xEF\xBC\x8C",
                                                 "\xD9\xA3",
                                                 "<|im_end|>",
                                                 "<tool>",
                                                 "hello",
                                                 " world",
                                                 "\xFF",
                                                 "\xC0",
                                                 "\x80",
                                                 "\xE4\xBD",
                                                 "\xED\xA0\x80",
                                                 "\x00",
                                                 "\x7F"};
  std::uniform_int_distribution<int> len(0, 40);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(atoms.size()) - 1);
  std::uniform_int_distribution<int> byte(0, 255);
  std::uniform_int_distribution<int> coin(0, 9);
  std::string s;
  const int n = len(rng);
  for (int i = 0; i < n; ++i)
  {
    if (coin(rng) == 0)
      s.push_back(static_cast<char>(byte(rng)));
    else
      s += atoms[pick(rng)];
  }
  return s;
}

TEST(Tokenizer, RandomBytesRoundTrip)
{
  const Tokenizer raw = load(handcraftedDoc(true, false));
  const Tokenizer nfc = load(handcraftedDoc(true, true), "nfc.json");
  std::mt19937 rng(7);
  for (int i = 0; i < 2000; ++i)
  {
    const std::string text = randomText(rng);
    EXPECT_EQ(raw.decode(raw.encode(text)), text);
    EXPECT_EQ(raw.decode(raw.encode(text, false)), text);
    EXPECT_EQ(nfc.decode(nfc.encode(text)), dh_vlm::text::nfcNormalize(text));
    std::string joined;
    for (const std::string& piece : raw.preTokenize(text))
      joined += piece;
    EXPECT_EQ(joined, text);
  }
  // Every single byte value alone.
  for (int b = 0; b < 256; ++b)
  {
    const std::string one(1, static_cast<char>(b));
    EXPECT_EQ(raw.decode(raw.encode(one)), one);
  }
}

TEST(Tokenizer, ConcurrentEncodeMatchesSerial)
{
  // encode is const and shares a word cache; threads must see the same results as one thread.
  const Tokenizer tok = load(handcraftedDoc(false, false));
  std::mt19937 rng(11);
  std::vector<std::string> texts;
  for (int i = 0; i < 400; ++i)
    texts.push_back(randomText(rng));
  std::vector<Ids> serial;
  for (const auto& t : texts)
    serial.push_back(tok.encode(t));
  const Tokenizer fresh = load(handcraftedDoc(false, false), "fresh.json");
  std::vector<std::vector<Ids>> results(4);
  std::vector<std::thread> threads;
  for (int k = 0; k < 4; ++k)
    threads.emplace_back(
        [&, k]
        {
          for (int rep = 0; rep < 5; ++rep)
            for (const auto& t : texts)
              results[k].push_back(fresh.encode(t));
        });
  for (auto& th : threads)
    th.join();
  for (int k = 0; k < 4; ++k)
    for (std::size_t i = 0; i < results[k].size(); ++i)
      ASSERT_EQ(results[k][i], serial[i % texts.size()]);
}

TEST(Tokenizer, LongRunsEncode)
{
  const Tokenizer tok = load(handcraftedDoc(false, false));
  const std::string letters(200000, 'l');
  const Ids ids = tok.encode(letters);
  ASSERT_EQ(ids.size(), 100000u);
  EXPECT_EQ(ids.front(), 256);
  EXPECT_EQ(tok.decode(ids), letters);
  const std::string spaces(50000, ' ');
  EXPECT_EQ(tok.decode(tok.encode(spaces + "x" + spaces)), spaces + "x" + spaces);
}

// Naive BPE: merge the best-ranked pair (all its occurrences, left to right) until none is left.
Ids naiveBpe(const std::map<std::pair<std::string, std::string>, int>& ranks, const Tokenizer& tok,
             const std::string& piece)
{
  std::vector<std::string> symbols;
  for (unsigned char c : piece)
    symbols.push_back(dh_vlm::text::byteToUnicode()[c]);
  while (true)
  {
    int best = -1;
    std::pair<std::string, std::string> best_pair;
    for (std::size_t i = 0; i + 1 < symbols.size(); ++i)
    {
      auto it = ranks.find({symbols[i], symbols[i + 1]});
      if (it != ranks.end() && (best < 0 || it->second < best))
      {
        best = it->second;
        best_pair = it->first;
      }
    }
    if (best < 0)
      break;
    std::vector<std::string> next;
    for (std::size_t i = 0; i < symbols.size(); ++i)
    {
      if (i + 1 < symbols.size() && symbols[i] == best_pair.first && symbols[i + 1] == best_pair.second)
      {
        next.push_back(symbols[i] + symbols[i + 1]);
        ++i;
      }
      else
      {
        next.push_back(symbols[i]);
      }
    }
    symbols.swap(next);
  }
  Ids ids;
  for (const auto& s : symbols)
    ids.push_back(tok.tokenToId(s));
  return ids;
}

TEST(Tokenizer, HeapMergeMatchesNaiveLoop)
{
  // Merges over a small alphabet with overlapping pairs, so that merge order matters.
  Json doc = handcraftedDoc(false, false);
  Json& vocab = doc["model"]["vocab"];
  Json merges = Json::array();
  std::map<std::pair<std::string, std::string>, int> ranks;
  const std::vector<std::pair<std::string, std::string>> list = {
      {"a", "b"}, {"b", "a"},  {"ab", "a"},   {"a", "a"},  {"ba", "b"},  {"aa", "b"}, {"ab", "ab"},
      {"b", "b"}, {"a", "ba"}, {"abab", "a"}, {"bb", "a"}, {"aa", "aa"}, {"ab", "b"}};
  int next = 268;
  for (const auto& m : list)
  {
    if (!vocab.contains(m.first + m.second))
      vocab[m.first + m.second] = next++;
    ranks.emplace(m, static_cast<int>(ranks.size()));
    merges.push_back(m.first + " " + m.second);
  }
  doc["model"]["merges"] = merges;
  const Tokenizer tok = load(doc, "abab.json");
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> len(1, 30);
  std::uniform_int_distribution<int> coin(0, 1);
  for (int i = 0; i < 3000; ++i)
  {
    std::string word;
    const int n = len(rng);
    for (int k = 0; k < n; ++k)
      word.push_back(coin(rng) ? 'a' : 'b');
    ASSERT_EQ(tok.encode(word), naiveBpe(ranks, tok, word)) << word;
  }
}

TEST(Tokenizer, IgnoreMergesTakesWholeWordsFromVocab)
{
  // "lll" is in the vocabulary but no merge builds it: only ignore_merges finds it.
  Json doc = handcraftedDoc(false, false);
  doc["model"]["vocab"]["lll"] = 268;
  EXPECT_EQ(load(doc, "merges.json").encode("lll"), (Ids{256, asciiId('l')}));
  doc["model"]["ignore_merges"] = true;
  const Tokenizer tok = load(doc, "ignore.json");
  EXPECT_EQ(tok.encode("lll"), (Ids{268}));
  EXPECT_EQ(tok.encode("hello llll"), (Ids{262, tok.tokenToId("\xC4\xA0"), 256, 256}));
}

TEST(Tokenizer, Gpt2StyleByteLevelRegex)
{
  Json doc = handcraftedDoc(false, false);
  doc["pre_tokenizer"] = {{"type", "ByteLevel"}, {"add_prefix_space", false}, {"use_regex", true}};
  const Tokenizer tok = load(doc, "gpt2.json");
  // GPT-2 keeps digit runs and the leading space together.
  EXPECT_EQ(tok.preTokenize("abc 12345"), (Pieces{"abc", " 12345"}));
}

TEST(ChatTemplate, QwenFormat)
{
  using dh_vlm::text::applyChatTemplate;
  using dh_vlm::text::ChatMessage;
  EXPECT_EQ(applyChatTemplate({{"user", "Hi"}}, true),
            "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n"
            "<|im_start|>user\nHi<|im_end|>\n"
            "<|im_start|>assistant\n");
  EXPECT_EQ(applyChatTemplate({{"system", "Drive."}, {"user", "Go?"}, {"assistant", "Yes."}}, false),
            "<|im_start|>system\nDrive.<|im_end|>\n<|im_start|>user\nGo?<|im_end|>\n"
            "<|im_start|>assistant\nYes.<|im_end|>\n");
  EXPECT_EQ(applyChatTemplate({{"user", "Hi"}}, false, ""), "<|im_start|>user\nHi<|im_end|>\n");
  EXPECT_EQ(applyChatTemplate({}, true), "<|im_start|>assistant\n");
  EXPECT_EQ(applyChatTemplate({{"user", "Hi"}}, false, dh_vlm::text::kQwen25DefaultSystemPrompt),
            "<|im_start|>system\nYou are Qwen, created by Alibaba Cloud. You are a helpful assistant.<|im_end|>\n"
            "<|im_start|>user\nHi<|im_end|>\n");

  const Tokenizer tok = load(handcraftedDoc(false, false));
  const Ids ids = tok.encode(applyChatTemplate({{"user", "hello"}}, true, ""));
  EXPECT_EQ(ids, (Ids{265,          asciiId('u'), asciiId('s'), asciiId('e'), asciiId('r'), 198,          262,
                      266,          198,          265,          asciiId('a'), asciiId('s'), asciiId('s'), asciiId('i'),
                      asciiId('s'), asciiId('t'), asciiId('a'), asciiId('n'), asciiId('t'), 198}));
}

// ------------------------------------------------------------------ error paths

// Loads a modified document and returns the error's field; the file must be named too.
std::string loadError(const Json& doc)
{
  const std::string path = writeFile("bad.json", doc.dump());
  try
  {
    Tokenizer::fromFile(path);
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), path) << e.what();
    return e.field();
  }
  ADD_FAILURE() << "no exception for " << doc.dump().substr(0, 200);
  return "";
}

TEST(TokenizerErrors, MissingFileAndMalformedJson)
{
  try
  {
    Tokenizer::fromFile("/nonexistent/dir/tokenizer.json");
    FAIL() << "no exception";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), "/nonexistent/dir/tokenizer.json");
  }
  const std::string path = writeFile("malformed.json", "{\"model\": {\"vocab\": ");
  try
  {
    Tokenizer::fromFile(path);
    FAIL() << "no exception";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), path);
    EXPECT_NE(std::string(e.what()).find("malformed JSON"), std::string::npos);
  }
  EXPECT_EQ(loadError(Json::array()), "");
}

TEST(TokenizerErrors, ModelFields)
{
  const Json good = handcraftedDoc(false, false);
  Json doc = good;
  doc.erase("model");
  EXPECT_EQ(loadError(doc), "model");
  doc = good;
  doc["model"]["type"] = "WordPiece";
  EXPECT_EQ(loadError(doc), "model.type");
  doc = good;
  doc["model"].erase("vocab");
  EXPECT_EQ(loadError(doc), "model.vocab");
  doc = good;
  doc["model"]["vocab"]["hello"] = "x";
  EXPECT_EQ(loadError(doc), "model.vocab[\"hello\"]");
  doc = good;
  doc["model"]["vocab"]["hello"] = -3;
  EXPECT_EQ(loadError(doc), "model.vocab[\"hello\"]");
  doc = good;
  doc["model"]["vocab"]["zz"] = 262;  // same id as "hello"
  const std::string field = loadError(doc);
  EXPECT_TRUE(field == "model.vocab[\"zz\"]" || field == "model.vocab[\"hello\"]") << field;
  doc = good;
  doc["model"]["vocab"].erase("\xC4\xA0");  // the byte 0x20
  EXPECT_EQ(loadError(doc), "model.vocab");
  doc = good;
  doc["model"]["dropout"] = 0.1;
  EXPECT_EQ(loadError(doc), "model.dropout");
  doc = good;
  doc["model"]["continuing_subword_prefix"] = "##";
  EXPECT_EQ(loadError(doc), "model.continuing_subword_prefix");
}

TEST(TokenizerErrors, Merges)
{
  const Json good = handcraftedDoc(false, false);
  Json doc = good;
  doc["model"].erase("merges");
  EXPECT_EQ(loadError(doc), "model.merges");
  doc = good;
  doc["model"]["merges"][0] = "ll";  // no separator
  EXPECT_EQ(loadError(doc), "model.merges[0]");
  doc = good;
  doc["model"]["merges"][1] = "hx e";  // unknown left token
  EXPECT_EQ(loadError(doc), "model.merges[1]");
  doc = good;
  doc["model"]["merges"][2] = "he zq";  // unknown right token
  EXPECT_EQ(loadError(doc), "model.merges[2]");
  doc = good;
  doc["model"]["merges"].push_back("x y");  // "xy" is not in the vocabulary
  EXPECT_EQ(loadError(doc), "model.merges[8]");
  doc = good;
  doc["model"]["merges"][3] = Json::array({"a", "b", "c"});
  EXPECT_EQ(loadError(doc), "model.merges[3]");
  doc = good;
  doc["model"]["merges"][4] = 5;
  EXPECT_EQ(loadError(doc), "model.merges[4]");
}

TEST(TokenizerErrors, AddedTokens)
{
  const Json good = handcraftedDoc(false, false);
  Json doc = good;
  doc["added_tokens"][0]["id"] = 262;  // "hello"'s id
  EXPECT_EQ(loadError(doc), "added_tokens[0].id");
  doc = good;
  doc["added_tokens"][1].erase("content");
  EXPECT_EQ(loadError(doc), "added_tokens[1].content");
  doc = good;
  doc["added_tokens"][2]["id"] = "x";
  EXPECT_EQ(loadError(doc), "added_tokens[2].id");
  doc = good;
  doc["added_tokens"][0]["content"] = "hello";  // exists with id 262
  EXPECT_EQ(loadError(doc), "added_tokens[0].content");
  doc = good;
  doc["added_tokens"][0]["lstrip"] = true;
  EXPECT_EQ(loadError(doc), "added_tokens[0].lstrip");
  doc = good;
  doc["added_tokens"] = Json::object();
  EXPECT_EQ(loadError(doc), "added_tokens");
}

TEST(TokenizerErrors, NormalizerPreTokenizerDecoder)
{
  const Json good = handcraftedDoc(false, false);
  Json doc = good;
  doc["normalizer"] = {{"type", "NFKC"}};
  EXPECT_EQ(loadError(doc), "normalizer.type");
  doc = good;
  doc["pre_tokenizer"]["pretokenizers"][0]["pattern"]["Regex"] = "(\\p{L}";
  EXPECT_EQ(loadError(doc), "pre_tokenizer.pretokenizers[0].pattern.Regex");
  doc = good;
  doc["pre_tokenizer"]["pretokenizers"][0]["behavior"] = "Removed";
  EXPECT_EQ(loadError(doc), "pre_tokenizer.pretokenizers[0].behavior");
  doc = good;
  doc["pre_tokenizer"]["pretokenizers"][1]["add_prefix_space"] = true;
  EXPECT_EQ(loadError(doc), "pre_tokenizer.pretokenizers[1].add_prefix_space");
  doc = good;
  doc["pre_tokenizer"] = {{"type", "Whitespace"}};
  EXPECT_EQ(loadError(doc), "pre_tokenizer.type");
  doc = good;
  doc["pre_tokenizer"]["pretokenizers"].erase(1);
  EXPECT_EQ(loadError(doc), "pre_tokenizer");
  doc = good;
  doc.erase("decoder");
  EXPECT_EQ(loadError(doc), "decoder");
  doc = good;
  doc["decoder"] = {{"type", "WordPiece"}};
  EXPECT_EQ(loadError(doc), "decoder.type");
  doc = good;
  doc["post_processor"] = {{"type", "TemplateProcessing"}};
  EXPECT_EQ(loadError(doc), "post_processor.type");
}

}  // namespace
