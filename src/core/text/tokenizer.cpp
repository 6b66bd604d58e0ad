// Byte-level BPE tokenizer: tokenizer.json loading and validation, encode (added tokens ->
// NFC -> regex split -> byte alphabet -> ranked merges), decode, and the Qwen chat template.
#include "dh_vlm/text/tokenizer.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <queue>
#include <sstream>
#include <unordered_map>

#include "dh_vlm/common/error.h"
#include "dh_vlm/text/tokenizer_text.h"

namespace dh_vlm
{
namespace text
{
const char* const kQwen2DefaultSystemPrompt = "You are a helpful assistant.";
const char* const kQwen25DefaultSystemPrompt = "You are Qwen, created by Alibaba Cloud. You are a helpful assistant.";

namespace
{
using Json = nlohmann::json;

enum class IdKind : uint8_t
{
  kNone,
  kVocab,
  kAdded,
  kSpecial
};

uint64_t pairKey(int32_t left, int32_t right)
{
  return (static_cast<uint64_t>(static_cast<uint32_t>(left)) << 32) | static_cast<uint32_t>(right);
}

std::string inQuotes(const std::string& s)
{
  return "'" + s + "'";
}

// Member that is present and not null, or nullptr.
const Json* member(const Json& object, const char* key)
{
  auto it = object.find(key);
  if (it == object.end() || it->is_null())
    return nullptr;
  return &*it;
}

bool boolMember(const Json& object, const char* key, bool fallback, const std::string& file, const std::string& field)
{
  const Json* value = member(object, key);
  if (value == nullptr)
    return fallback;
  if (!value->is_boolean())
    throw Error(file, field + "." + key, "expected true or false");
  return value->get<bool>();
}

std::string typeOf(const Json& object, const std::string& file, const std::string& field)
{
  if (!object.is_object())
    throw Error(file, field, "expected an object");
  const Json* type = member(object, "type");
  if (type == nullptr || !type->is_string())
    throw Error(file, field + ".type", "missing or not a string");
  return type->get<std::string>();
}

// Ids index dense tables; this bound (16 Mi, > 100x Qwen2's 151,665) keeps a typo in a file
// from allocating gigabytes.
constexpr int64_t kMaxTokenId = (int64_t{1} << 24) - 1;

// Largest id a file may use: real files number their tokens densely, so ids are also bounded by
// the number of tokens the file declares (with room for holes). Without that, an 8 KB file with
// one id near 2^24 made the dense tables take over 1 GB.
int64_t maxTokenId(const Json& root)
{
  std::size_t declared = 0;
  const Json* model = member(root, "model");
  if (model != nullptr && model->is_object())
    if (const Json* vocab = member(*model, "vocab"))
      declared += vocab->is_object() ? vocab->size() : 0;
  if (const Json* added = member(root, "added_tokens"))
    declared += added->is_array() ? added->size() : 0;
  return std::min<int64_t>(kMaxTokenId, 2 * static_cast<int64_t>(declared) + 1024);
}
}  // namespace

struct Tokenizer::Impl
{
  std::string source;
  std::unordered_map<std::string, int32_t> token_to_id;
  std::vector<std::string> id_to_token;
  std::vector<std::string> id_bytes;  // what decode writes for each id
  std::vector<IdKind> id_kind;
  std::array<int32_t, 256> byte_id{};
  struct Merge
  {
    int32_t rank;
    int32_t merged;
  };
  std::unordered_map<uint64_t, Merge> merges;
  std::vector<AddedToken> added;
  LiteralMatcher all_added;    // used with parse_special
  LiteralMatcher plain_added;  // non-special added tokens only
  std::vector<int32_t> all_added_ids;
  std::vector<int32_t> plain_added_ids;
  std::vector<RegexSplitter> splitters;
  bool nfc = false;
  bool ignore_merges = false;
  int64_t max_id = kMaxTokenId;

  mutable std::mutex cache_mutex;
  mutable std::unordered_map<std::string, std::vector<int32_t>> cache;

  void setId(int32_t id, const std::string& token, IdKind kind)
  {
    if (static_cast<std::size_t>(id) >= id_to_token.size())
    {
      id_to_token.resize(id + 1);
      id_bytes.resize(id + 1);
      id_kind.resize(id + 1, IdKind::kNone);
    }
    id_to_token[id] = token;
    id_kind[id] = kind;
  }

  void parseModel(const Json& root);
  void parseAddedTokens(const Json& root);
  void parseNormalizer(const Json& root);
  void parsePreTokenizer(const Json& root);
  void parseDecoderAndPostProcessor(const Json& root);

  struct Segment
  {
    std::string text;
    int32_t added_id;  // -1 for ordinary text
  };
  std::vector<Segment> segments(const std::string& text, bool parse_special) const;
  std::vector<std::string> splitOrdinary(const std::string& text) const;
  void bpe(const std::string& piece, std::vector<int32_t>* ids) const;
  void bpeUncached(const std::string& piece, std::vector<int32_t>* ids) const;
};

void Tokenizer::Impl::parseModel(const Json& root)
{
  const Json* model = member(root, "model");
  if (model == nullptr || !model->is_object())
    throw Error(source, "model", "missing or not an object");
  if (const Json* type = member(*model, "type"))
  {
    if (!type->is_string() || type->get<std::string>() != "BPE")
      throw Error(source, "model.type", "only BPE models are supported, got " + type->dump());
  }
  if (const Json* dropout = member(*model, "dropout"))
  {
    if (!dropout->is_number() || dropout->get<double>() != 0.0)
      throw Error(source, "model.dropout", "BPE dropout is not supported (expected null)");
  }
  for (const char* key : {"continuing_subword_prefix", "end_of_word_suffix"})
  {
    const Json* affix = member(*model, key);
    if (affix != nullptr && (!affix->is_string() || !affix->get<std::string>().empty()))
      throw Error(source, std::string("model.") + key, "only an empty affix is supported for byte-level BPE");
  }
  if (boolMember(*model, "byte_fallback", false, source, "model"))
    throw Error(source, "model.byte_fallback", "byte fallback is not supported (byte-level BPE needs none)");
  ignore_merges = boolMember(*model, "ignore_merges", false, source, "model");

  const Json* vocab = member(*model, "vocab");
  if (vocab == nullptr || !vocab->is_object())
    throw Error(source, "model.vocab", "missing or not an object");
  for (auto it = vocab->begin(); it != vocab->end(); ++it)
  {
    const std::string field = "model.vocab[\"" + it.key() + "\"]";
    if (!it.value().is_number_integer() || it.value().get<int64_t>() < 0 || it.value().get<int64_t>() > max_id)
      throw Error(source, field,
                  "expected an integer id in [0, " + std::to_string(max_id) +
                      "] (bounded by the number of tokens the file declares), got " + it.value().dump());
    const auto id = static_cast<int32_t>(it.value().get<int64_t>());
    if (static_cast<std::size_t>(id) < id_kind.size() && id_kind[id] != IdKind::kNone)
      throw Error(source, field, "id " + std::to_string(id) + " is also used by " + inQuotes(id_to_token[id]));
    setId(id, it.key(), IdKind::kVocab);
    token_to_id[it.key()] = id;
    // A token outside the byte alphabet decodes to its own bytes (as Hugging Face's ByteLevel
    // decoder does).
    if (!byteLevelToBytes(it.key(), &id_bytes[id]))
      id_bytes[id] = it.key();
  }
  for (int b = 0; b < 256; ++b)
  {
    auto it = token_to_id.find(byteToUnicode()[b]);
    if (it == token_to_id.end())
    {
      char hex[8];
      std::snprintf(hex, sizeof(hex), "0x%02X", b);
      throw Error(source, "model.vocab",
                  "byte-level token " + inQuotes(byteToUnicode()[b]) + " for byte " + hex +
                      " is missing; a byte-level BPE vocabulary needs all 256");
    }
    byte_id[b] = it->second;
  }

  const Json* merge_list = member(*model, "merges");
  if (merge_list == nullptr || !merge_list->is_array())
    throw Error(source, "model.merges", "missing or not an array");
  for (std::size_t i = 0; i < merge_list->size(); ++i)
  {
    const Json& entry = (*merge_list)[i];
    const std::string field = "model.merges[" + std::to_string(i) + "]";
    std::string left, right;
    if (entry.is_string())
    {
      const std::string s = entry.get<std::string>();
      const std::size_t space = s.find(' ');
      if (space == std::string::npos || space == 0 || space + 1 >= s.size())
        throw Error(source, field, "expected \"LEFT RIGHT\", got " + entry.dump());
      left = s.substr(0, space);
      right = s.substr(space + 1);
    }
    else if (entry.is_array() && entry.size() == 2 && entry[0].is_string() && entry[1].is_string())
    {
      left = entry[0].get<std::string>();
      right = entry[1].get<std::string>();
    }
    else
    {
      throw Error(source, field, "expected \"LEFT RIGHT\" or [LEFT, RIGHT], got " + entry.dump());
    }
    auto l = token_to_id.find(left);
    if (l == token_to_id.end())
      throw Error(source, field, "left token " + inQuotes(left) + " is not in model.vocab");
    auto r = token_to_id.find(right);
    if (r == token_to_id.end())
      throw Error(source, field, "right token " + inQuotes(right) + " is not in model.vocab");
    auto m = token_to_id.find(left + right);
    if (m == token_to_id.end())
      throw Error(source, field, "merged token " + inQuotes(left + right) + " is not in model.vocab");
    // A repeated pair keeps its first (best) rank.
    merges.emplace(pairKey(l->second, r->second), Merge{static_cast<int32_t>(i), m->second});
  }
}

void Tokenizer::Impl::parseAddedTokens(const Json& root)
{
  const Json* list = member(root, "added_tokens");
  if (list == nullptr)
    return;
  if (!list->is_array())
    throw Error(source, "added_tokens", "expected an array");
  std::vector<std::string> all_contents, plain_contents;
  for (std::size_t i = 0; i < list->size(); ++i)
  {
    const Json& entry = (*list)[i];
    const std::string field = "added_tokens[" + std::to_string(i) + "]";
    if (!entry.is_object())
      throw Error(source, field, "expected an object");
    const Json* id = member(entry, "id");
    if (id == nullptr || !id->is_number_integer() || id->get<int64_t>() < 0 || id->get<int64_t>() > max_id)
      throw Error(source, field + ".id",
                  "missing or not an integer in [0, " + std::to_string(max_id) +
                      "] (bounded by the number of tokens the file declares)");
    const Json* content = member(entry, "content");
    if (content == nullptr || !content->is_string() || content->get<std::string>().empty())
      throw Error(source, field + ".content", "missing, empty or not a string");
    for (const char* flag : {"lstrip", "rstrip", "single_word"})
    {
      if (boolMember(entry, flag, false, source, field))
        throw Error(source, field + "." + flag, "only false is supported");
    }
    AddedToken token;
    token.id = static_cast<int32_t>(id->get<int64_t>());
    token.content = content->get<std::string>();
    token.special = boolMember(entry, "special", false, source, field);

    auto existing = token_to_id.find(token.content);
    if (existing != token_to_id.end() && existing->second != token.id)
      throw Error(source, field + ".content",
                  inQuotes(token.content) + " already has id " + std::to_string(existing->second));
    if (static_cast<std::size_t>(token.id) < id_kind.size() && id_kind[token.id] != IdKind::kNone &&
        id_to_token[token.id] != token.content)
      throw Error(source, field + ".id",
                  "id " + std::to_string(token.id) + " is already used by " + inQuotes(id_to_token[token.id]));
    setId(token.id, token.content, token.special ? IdKind::kSpecial : IdKind::kAdded);
    id_bytes[token.id] = token.content;
    token_to_id[token.content] = token.id;
    all_contents.push_back(token.content);
    all_added_ids.push_back(token.id);
    if (!token.special)
    {
      plain_contents.push_back(token.content);
      plain_added_ids.push_back(token.id);
    }
    added.push_back(token);
  }
  all_added = LiteralMatcher(all_contents);
  plain_added = LiteralMatcher(plain_contents);
}

void Tokenizer::Impl::parseNormalizer(const Json& root)
{
  const Json* normalizer = member(root, "normalizer");
  if (normalizer == nullptr)
    return;
  const std::string type = typeOf(*normalizer, source, "normalizer");
  if (type == "NFC")
  {
    nfc = true;
    return;
  }
  if (type == "Sequence")
  {
    const Json* list = member(*normalizer, "normalizers");
    if (list == nullptr || !list->is_array())
      throw Error(source, "normalizer.normalizers", "missing or not an array");
    for (std::size_t i = 0; i < list->size(); ++i)
    {
      const std::string field = "normalizer.normalizers[" + std::to_string(i) + "]";
      if (typeOf((*list)[i], source, field) != "NFC")
        throw Error(source, field + ".type", "only NFC normalization is supported");
      nfc = true;
    }
    return;
  }
  throw Error(source, "normalizer.type", "only NFC normalization is supported, got " + inQuotes(type));
}

void Tokenizer::Impl::parsePreTokenizer(const Json& root)
{
  const Json* pre = member(root, "pre_tokenizer");
  if (pre == nullptr)
    throw Error(source, "pre_tokenizer", "missing; a byte-level BPE needs a ByteLevel pre-tokenizer");
  std::vector<std::pair<const Json*, std::string>> steps;
  if (typeOf(*pre, source, "pre_tokenizer") == "Sequence")
  {
    const Json* list = member(*pre, "pretokenizers");
    if (list == nullptr || !list->is_array())
      throw Error(source, "pre_tokenizer.pretokenizers", "missing or not an array");
    for (std::size_t i = 0; i < list->size(); ++i)
      steps.emplace_back(&(*list)[i], "pre_tokenizer.pretokenizers[" + std::to_string(i) + "]");
  }
  else
  {
    steps.emplace_back(pre, "pre_tokenizer");
  }
  bool byte_level = false;
  for (std::size_t i = 0; i < steps.size(); ++i)
  {
    const Json& step = *steps[i].first;
    const std::string& field = steps[i].second;
    const std::string type = typeOf(step, source, field);
    if (byte_level)
      throw Error(source, field, "ByteLevel must be the last pre-tokenizer");
    if (type == "Split")
    {
      const Json* pattern = member(step, "pattern");
      const Json* regex = pattern != nullptr && pattern->is_object() ? member(*pattern, "Regex") : nullptr;
      if (regex == nullptr || !regex->is_string())
        throw Error(source, field + ".pattern", "expected {\"Regex\": \"...\"}");
      const Json* behavior = member(step, "behavior");
      if (behavior == nullptr || !behavior->is_string() || behavior->get<std::string>() != "Isolated")
        throw Error(source, field + ".behavior", "only \"Isolated\" is supported");
      if (boolMember(step, "invert", false, source, field))
        throw Error(source, field + ".invert", "only false is supported");
      splitters.emplace_back(regex->get<std::string>(), source, field + ".pattern.Regex");
    }
    else if (type == "ByteLevel")
    {
      // Hugging Face's defaults: add_prefix_space = true, use_regex = true.
      if (boolMember(step, "add_prefix_space", true, source, field))
        throw Error(source, field + ".add_prefix_space", "only false is supported");
      if (boolMember(step, "use_regex", true, source, field))
        splitters.emplace_back(kGpt2SplitPattern, source, field);
      byte_level = true;
    }
    else
    {
      throw Error(source, field + ".type", "unsupported pre-tokenizer " + inQuotes(type) + " (Split or ByteLevel)");
    }
  }
  if (!byte_level)
    throw Error(source, "pre_tokenizer", "no ByteLevel step; only byte-level BPE is supported");
}

void Tokenizer::Impl::parseDecoderAndPostProcessor(const Json& root)
{
  const Json* decoder = member(root, "decoder");
  if (decoder == nullptr)
    throw Error(source, "decoder", "missing; expected ByteLevel");
  const std::string type = typeOf(*decoder, source, "decoder");
  if (type != "ByteLevel")
    throw Error(source, "decoder.type", "only the ByteLevel decoder is supported, got " + inQuotes(type));
  if (const Json* post = member(root, "post_processor"))
  {
    // ByteLevel post-processing only moves offsets; templates that add tokens are not supported.
    const std::string post_type = typeOf(*post, source, "post_processor");
    if (post_type != "ByteLevel")
      throw Error(source, "post_processor.type", "only ByteLevel (or null) is supported, got " + inQuotes(post_type));
  }
}

std::vector<Tokenizer::Impl::Segment> Tokenizer::Impl::segments(const std::string& text, bool parse_special) const
{
  const LiteralMatcher& matcher = parse_special ? all_added : plain_added;
  const std::vector<int32_t>& ids = parse_special ? all_added_ids : plain_added_ids;
  std::vector<Segment> out;
  std::size_t last = 0;
  for (const LiteralMatcher::Match& m : matcher.findAll(text))
  {
    if (m.begin > last)
      out.push_back({text.substr(last, m.begin - last), -1});
    out.push_back({text.substr(m.begin, m.length), ids[m.literal]});
    last = m.begin + m.length;
  }
  if (last < text.size())
    out.push_back({text.substr(last), -1});
  return out;
}

std::vector<std::string> Tokenizer::Impl::splitOrdinary(const std::string& text) const
{
  std::vector<std::string> pieces{nfc ? nfcNormalize(text) : text};
  for (const RegexSplitter& splitter : splitters)
  {
    std::vector<std::string> next;
    for (const std::string& piece : pieces)
    {
      std::vector<std::string> parts = splitter.split(piece);
      next.insert(next.end(), std::make_move_iterator(parts.begin()), std::make_move_iterator(parts.end()));
    }
    pieces.swap(next);
  }
  return pieces;
}

void Tokenizer::Impl::bpe(const std::string& piece, std::vector<int32_t>* ids) const
{
  if (piece.size() == 1)
  {
    ids->push_back(byte_id[static_cast<unsigned char>(piece[0])]);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(cache_mutex);
    auto it = cache.find(piece);
    if (it != cache.end())
    {
      ids->insert(ids->end(), it->second.begin(), it->second.end());
      return;
    }
  }
  std::vector<int32_t> word;
  bpeUncached(piece, &word);
  ids->insert(ids->end(), word.begin(), word.end());
  std::lock_guard<std::mutex> lock(cache_mutex);
  // Bounded: a long-running process over varied text must not grow without limit.
  if (cache.size() >= (1u << 16))
    cache.clear();
  cache.emplace(piece, std::move(word));
}

void Tokenizer::Impl::bpeUncached(const std::string& piece, std::vector<int32_t>* ids) const
{
  if (ignore_merges)
  {
    auto whole = token_to_id.find(bytesToByteLevel(piece));
    if (whole != token_to_id.end() && id_kind[whole->second] == IdKind::kVocab)
    {
      ids->push_back(whole->second);
      return;
    }
  }
  // Symbols in a doubly linked list; candidate merges in a heap ordered by (rank, position),
  // the order in which Hugging Face's BPE applies them. Stale candidates are skipped on pop.
  struct Symbol
  {
    int32_t id;
    int32_t prev;
    int32_t next;
  };
  struct Candidate
  {
    int32_t rank;
    int32_t pos;
    int32_t left;
    int32_t right;
    int32_t merged;
    bool operator>(const Candidate& o) const
    {
      return rank != o.rank ? rank > o.rank : pos > o.pos;
    }
  };
  const auto n = static_cast<int32_t>(piece.size());
  std::vector<Symbol> symbols(n);
  for (int32_t i = 0; i < n; ++i)
    symbols[i] = {byte_id[static_cast<unsigned char>(piece[i])], i - 1, i + 1 < n ? i + 1 : -1};
  std::priority_queue<Candidate, std::vector<Candidate>, std::greater<Candidate>> heap;
  auto offer = [&](int32_t pos)
  {
    const int32_t next = symbols[pos].next;
    if (next < 0)
      return;
    auto it = merges.find(pairKey(symbols[pos].id, symbols[next].id));
    if (it != merges.end())
      heap.push({it->second.rank, pos, symbols[pos].id, symbols[next].id, it->second.merged});
  };
  for (int32_t i = 0; i + 1 < n; ++i)
    offer(i);
  while (!heap.empty())
  {
    const Candidate c = heap.top();
    heap.pop();
    Symbol& left = symbols[c.pos];
    if (left.id != c.left || left.next < 0 || symbols[left.next].id != c.right)
      continue;
    Symbol& right = symbols[left.next];
    left.id = c.merged;
    right.id = -1;
    left.next = right.next;
    if (right.next >= 0)
      symbols[right.next].prev = c.pos;
    if (left.prev >= 0)
      offer(left.prev);
    offer(c.pos);
  }
  for (int32_t i = 0; i >= 0; i = symbols[i].next)
    ids->push_back(symbols[i].id);
}

Tokenizer::Tokenizer(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}

Tokenizer Tokenizer::fromFile(const std::string& path)
{
  std::ifstream in(path, std::ios::binary);
  if (!in)
    throw Error(path, "", "cannot open tokenizer file");
  std::ostringstream text;
  text << in.rdbuf();
  return fromJsonText(text.str(), path);
}

Tokenizer Tokenizer::fromJsonText(const std::string& json_text, const std::string& source)
{
  Json root;
  try
  {
    root = Json::parse(json_text);
  }
  catch (const Json::exception& e)  // parse_error, and out_of_range for numbers beyond a double
  {
    throw Error(source, "", std::string("malformed JSON: ") + e.what());
  }
  if (!root.is_object())
    throw Error(source, "", "top level is not a JSON object");
  auto impl = std::make_shared<Impl>();
  impl->source = source;
  impl->max_id = maxTokenId(root);
  impl->parseModel(root);
  impl->parseAddedTokens(root);
  impl->parseNormalizer(root);
  impl->parsePreTokenizer(root);
  impl->parseDecoderAndPostProcessor(root);
  return Tokenizer(std::move(impl));
}

std::vector<int32_t> Tokenizer::encode(const std::string& text, bool parse_special) const
{
  std::vector<int32_t> ids;
  for (const Impl::Segment& segment : impl_->segments(text, parse_special))
  {
    if (segment.added_id >= 0)
    {
      ids.push_back(segment.added_id);
      continue;
    }
    for (const std::string& piece : impl_->splitOrdinary(segment.text))
      impl_->bpe(piece, &ids);
  }
  return ids;
}

std::vector<std::string> Tokenizer::preTokenize(const std::string& text, bool parse_special) const
{
  std::vector<std::string> out;
  for (const Impl::Segment& segment : impl_->segments(text, parse_special))
  {
    if (segment.added_id >= 0)
    {
      out.push_back(segment.text);
      continue;
    }
    for (std::string& piece : impl_->splitOrdinary(segment.text))
      out.push_back(std::move(piece));
  }
  return out;
}

std::string Tokenizer::decode(const std::vector<int32_t>& ids, bool skip_special) const
{
  std::string out;
  for (std::size_t i = 0; i < ids.size(); ++i)
  {
    const int32_t id = ids[i];
    if (id < 0 || static_cast<std::size_t>(id) >= impl_->id_kind.size() || impl_->id_kind[id] == IdKind::kNone)
      throw Error("", "ids[" + std::to_string(i) + "]", "no token has id " + std::to_string(id));
    if (skip_special && impl_->id_kind[id] == IdKind::kSpecial)
      continue;
    out += impl_->id_bytes[id];
  }
  return out;
}

std::string Tokenizer::decodeToken(int32_t id) const
{
  return decode({id});
}

int32_t Tokenizer::tokenToId(const std::string& token) const
{
  auto it = impl_->token_to_id.find(token);
  return it == impl_->token_to_id.end() ? -1 : it->second;
}

const std::string& Tokenizer::idToToken(int32_t id) const
{
  if (id < 0 || static_cast<std::size_t>(id) >= impl_->id_kind.size() || impl_->id_kind[id] == IdKind::kNone)
    throw Error("", "id", "no token has id " + std::to_string(id));
  return impl_->id_to_token[id];
}

bool Tokenizer::isSpecial(int32_t id) const
{
  return id >= 0 && static_cast<std::size_t>(id) < impl_->id_kind.size() && impl_->id_kind[id] == IdKind::kSpecial;
}

int32_t Tokenizer::vocabSize() const
{
  return static_cast<int32_t>(impl_->id_kind.size());
}

const std::vector<AddedToken>& Tokenizer::addedTokens() const
{
  return impl_->added;
}

bool Tokenizer::normalizesNfc() const
{
  return impl_->nfc;
}

std::size_t Tokenizer::mergeCount() const
{
  return impl_->merges.size();
}

std::string applyChatTemplate(const std::vector<ChatMessage>& messages, bool add_generation_prompt,
                              const std::string& default_system)
{
  std::string out;
  if (!default_system.empty() && !messages.empty() && messages.front().role != "system")
    out += "<|im_start|>system\n" + default_system + "<|im_end|>\n";
  for (const ChatMessage& m : messages)
    out += "<|im_start|>" + m.role + "\n" + m.content + "<|im_end|>\n";
  if (add_generation_prompt)
    out += "<|im_start|>assistant\n";
  return out;
}

}  // namespace text
}  // namespace dh_vlm
