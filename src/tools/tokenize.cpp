// tokenize: encodes text with a tokenizer.json and prints the ids, or decodes ids.
//
//   tokenize --tokenizer tokenizer.json --text "Hello world"       # ids on one line
//   tokenize --tokenizer tokenizer.json --file input.txt [--lines] # --lines: one line of ids per input line
//   tokenize --tokenizer tokenizer.json --decode 9707 1879          # text
//   [--no-special]: special-token text is tokenized as ordinary text; [--pieces]: print tokens too
#include <cstdint>
#include <fstream>
#include <iostream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/text/tokenizer.h"

namespace
{
void printIds(const dh_vlm::text::Tokenizer& tok, const std::vector<int32_t>& ids, bool pieces)
{
  for (std::size_t i = 0; i < ids.size(); ++i)
    std::cout << (i ? " " : "") << ids[i];
  std::cout << "\n";
  if (pieces)
  {
    for (std::size_t i = 0; i < ids.size(); ++i)
      std::cout << (i ? " " : "") << tok.idToToken(ids[i]);
    std::cout << "\n";
  }
}
}  // namespace

int main(int argc, char** argv)
{
  std::string tokenizer_path, text, file;
  bool lines = false, no_special = false, pieces = false;
  std::vector<int32_t> ids;
  CLI::App app{"Encodes text with a tokenizer.json and prints the ids, or decodes ids to text.", "tokenize"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--tokenizer", tokenizer_path, "Hugging Face tokenizer.json")->required()->check(CLI::ExistingFile);
  CLI::Option_group* input = app.add_option_group("input", "what to encode or decode");
  input->add_option("--text", text, "text to encode (ids on one line)");
  CLI::Option* file_option = input->add_option("--file", file, "file to encode")->check(CLI::ExistingFile);
  CLI::Option* decode_option = input->add_option("--decode", ids, "ids to decode to text")
                                   ->check(dh_vlm::tools::integerIn(0, std::numeric_limits<int32_t>::max()));
  input->require_option(1);
  app.add_flag("--lines", lines, "with --file: one line of ids per input line")->needs(file_option);
  app.add_flag("--no-special", no_special, "tokenize special-token text as ordinary text");
  app.add_flag("--pieces", pieces, "also print the tokens, on a second line");
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  const bool parse_special = !no_special;
  try
  {
    const dh_vlm::text::Tokenizer tok = dh_vlm::text::Tokenizer::fromFile(tokenizer_path);
    if (decode_option->count() > 0)
    {
      std::cout << tok.decode(ids) << "\n";
      return 0;
    }
    if (file_option->count() > 0)
    {
      std::ifstream in(file, std::ios::binary);
      if (!in)
        throw dh_vlm::Error(file, "", "cannot open input file");
      if (lines)
      {
        std::string line;
        while (std::getline(in, line))
          printIds(tok, tok.encode(line, parse_special), pieces);
        return 0;
      }
      std::ostringstream all;
      all << in.rdbuf();
      text = all.str();
    }
    printIds(tok, tok.encode(text, parse_special), pieces);
  }
  catch (const std::exception& e)
  {
    std::cerr << "tokenize: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
