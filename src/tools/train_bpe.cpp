// train_bpe: trains a byte-level BPE tokenizer on text files and writes a Hugging Face
// tokenizer.json (Qwen2 schema), then reloads it and checks that the corpus round trips.
//
//   train_bpe --corpus a.txt b.txt --vocab-size 4096 --out tokenizer.json
//             [--special TOKEN]... [--no-default-specials] [--min-frequency N] [--no-nfc]
#include <chrono>
#include <fstream>
#include <iostream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/text/bpe_trainer.h"
#include "dh_vlm/text/tokenizer.h"
#include "dh_vlm/text/tokenizer_text.h"

namespace
{
double secondsSince(std::chrono::steady_clock::time_point start)
{
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}
}  // namespace

int main(int argc, char** argv)
{
  std::vector<std::string> corpus;
  std::vector<std::string> extra_specials;
  std::string out_path;
  dh_vlm::text::BpeTrainerOptions options;
  bool no_default_specials = false;
  CLI::App app{
      "Trains a byte-level BPE tokenizer on text files and writes a Hugging Face tokenizer.json (Qwen2 "
      "schema), then reloads it and checks that the corpus round trips. Default special tokens: "
      "<|endoftext|> <|im_start|> <|im_end|> (ids after the merges).",
      "train_bpe"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--corpus", corpus, "text files to train on")->required()->check(CLI::ExistingFile);
  app.add_option("--vocab-size", options.vocab_size, "vocabulary size: 256 bytes + merges + special tokens")
      ->required()
      ->check(dh_vlm::tools::integerIn(256, std::numeric_limits<int32_t>::max()));
  app.add_option("--out", out_path, "tokenizer.json to write")->required();
  // One token per --special, as before CLI11.
  app.add_option("--special", extra_specials, "extra special token (repeatable)")->allow_extra_args(false);
  app.add_flag("--no-default-specials", no_default_specials, "leave out the three default special tokens");
  app.add_option("--min-frequency", options.min_frequency, "pairs seen fewer times are never merged, at least 1")
      ->check(dh_vlm::tools::integerIn(1))
      ->capture_default_str();
  bool no_nfc = false;
  app.add_flag("--no-nfc", no_nfc, "no NFC normalization (training, written normalizer, round trip)");
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  options.nfc = !no_nfc;
  try
  {
    if (no_default_specials)
      options.special_tokens.clear();
    options.special_tokens.insert(options.special_tokens.end(), extra_specials.begin(), extra_specials.end());

    const auto start = std::chrono::steady_clock::now();
    dh_vlm::text::BpeTrainer trainer(options);
    std::size_t corpus_bytes = 0;
    for (const std::string& path : corpus)
    {
      std::ifstream in(path, std::ios::binary | std::ios::ate);
      if (in)
        corpus_bytes += static_cast<std::size_t>(in.tellg());
      trainer.addFile(path);
    }
    const double count_s = secondsSince(start);
    const auto train_start = std::chrono::steady_clock::now();
    const dh_vlm::text::BpeModel model = trainer.train();
    const double train_s = secondsSince(train_start);
    dh_vlm::text::writeTokenizerJson(model, out_path);
    std::cout << "train_bpe: " << corpus.size() << " file(s), " << corpus_bytes << " bytes, " << trainer.totalWords()
              << " words (" << trainer.distinctWords() << " distinct) counted in " << count_s << " s\n"
              << "train_bpe: " << model.merges.size() << " merges in " << train_s << " s; vocabulary "
              << model.vocab.size() + model.special_tokens.size() << " (256 bytes + " << model.vocab.size() - 256
              << " merged + " << model.special_tokens.size() << " special)\n";
    if (static_cast<int64_t>(model.vocab.size() + model.special_tokens.size()) < options.vocab_size)
      std::cout << "train_bpe: stopped below --vocab-size " << options.vocab_size << ": no pair occurs --min-frequency "
                << options.min_frequency << " times any more\n";

    // Reload what was written and round trip the corpus through it.
    const dh_vlm::text::Tokenizer tokenizer = dh_vlm::text::Tokenizer::fromFile(out_path);
    std::size_t tokens = 0;
    double encode_s = 0.0;
    for (const std::string& path : corpus)
    {
      std::ifstream in(path, std::ios::binary);
      std::ostringstream text;
      text << in.rdbuf();
      const auto encode_start = std::chrono::steady_clock::now();
      const std::vector<int32_t> ids = tokenizer.encode(text.str());
      encode_s += secondsSince(encode_start);
      tokens += ids.size();
      const std::string back = tokenizer.decode(ids);
      const std::string expected = options.nfc ? dh_vlm::text::nfcNormalize(text.str()) : text.str();
      if (back != expected)
        throw dh_vlm::Error(path, "", "round trip through " + out_path + " changed the text");
    }
    std::cout << "train_bpe: wrote " << out_path << "; corpus is " << tokens << " tokens ("
              << (tokens ? static_cast<double>(corpus_bytes) / tokens : 0.0) << " bytes/token), encoded at "
              << (encode_s > 0 ? corpus_bytes / encode_s / 1e6 : 0.0) << " MB/s, round trip ok\n";
  }
  catch (const std::exception& e)
  {
    std::cerr << "train_bpe: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
