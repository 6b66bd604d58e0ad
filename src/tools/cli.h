// cli.h: the command-line conventions every tool shares, on top of CLI11. `--help` prints the
// flags with their descriptions and exits 0; an unknown flag, a missing or malformed value or a
// value out of range prints "TOOL: error: MESSAGE" (CLI11's message names the flag) and exits
// kUsageError, so that scripts can tell a bad command line from a failed run (exit 1).
// Core libraries say what is wrong in their own terms ("evaluation mode: unknown mode 'x'");
// a tool that passed a flag's value reports the flag instead (flagMessage).
// Header-only: every src/tools/*.cpp is built as an executable.
#pragma once

#include <CLI/CLI.hpp>

#include <exception>
#include <iostream>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace tools
{
constexpr int kUsageError = 2;

// Errors start with the app's name (give CLI::App the tool's name), so that a script running
// several tools shows which one refused; help columns wide enough for "--flag TYPE REQUIRED".
inline void configureApp(CLI::App& app)
{
  app.failure_message([](const CLI::App* a, const CLI::Error& e)
                      { return a->get_name() + ": error: " + e.what() + "\nRun with --help for more information.\n"; });
  app.get_formatter()->column_width(34);
}

// Parses the command line. Returns the exit code when main should stop here (0 after --help,
// kUsageError after a bad command line), nothing when the tool should run.
inline std::optional<int> parseCommandLine(CLI::App& app, int argc, char** argv)
{
  try
  {
    app.parse(argc, argv);
  }
  catch (const CLI::ParseError& e)
  {
    if (e.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success))
    {
      return app.exit(e);  // --help
    }
    // CLI11 checks required flags before it reports unknown ones, but a misspelt flag is the
    // likelier cause ("--ot x" would otherwise read "--out is required"): name it first.
    const std::vector<std::string> unknown = app.remaining();
    if (!unknown.empty() && e.get_exit_code() != static_cast<int>(CLI::ExitCodes::ExtrasError))
    {
      app.exit(CLI::ExtrasError(unknown));
    }
    else
    {
      app.exit(e);
    }
    return kUsageError;
  }
  return std::nullopt;
}

// An integer in [min, max]. CLI11's own Range and PositiveNumber check doubles and report
// "abc" as out of range (with DBL_MAX spelt out); this one says what was wrong with the text.
// No description of its own: the option's help text states the range.
inline CLI::Validator integerIn(long long min, long long max = std::numeric_limits<long long>::max())
{
  return CLI::Validator(
      [min, max](std::string& text) -> std::string
      {
        long long value = 0;
        if (!CLI::detail::lexical_cast(text, value))
        {
          return "expected an integer, got '" + text + "'";
        }
        if (value < min || value > max)
        {
          return max == std::numeric_limits<long long>::max()
                     ? "must be at least " + std::to_string(min) + ", got " + text
                     : "must be in " + std::to_string(min) + ".." + std::to_string(max) + ", got " + text;
        }
        return std::string();
      },
      "");
}

// {core field, flag}: the flag whose value the tool passed as that field.
using FlagOfField = std::vector<std::pair<std::string, std::string>>;

// The message of `e` as the tool prints it: a dh_vlm::Error about a field in `flags` names the
// flag instead ("FILE: evaluation mode: MESSAGE" -> "FILE: --mode: MESSAGE"); anything else as
// it is.
inline std::string flagMessage(const std::exception& e, const FlagOfField& flags)
{
  const auto* error = dynamic_cast<const dh_vlm::Error*>(&e);
  if (error == nullptr || error->field().empty())
  {
    return e.what();
  }
  for (const auto& [field, flag] : flags)
  {
    if (error->field() != field)
    {
      continue;
    }
    // what() is "FILE: FIELD: MESSAGE" with empty parts left out (common/error.h).
    const std::string file = error->file().empty() ? "" : error->file() + ": ";
    const std::string prefix = file + field + ": ";
    const std::string what = e.what();
    const std::string message = what.compare(0, prefix.size(), prefix) == 0 ? what.substr(prefix.size()) : what;
    return file + flag + ": " + message;
  }
  return e.what();
}

}  // namespace tools
}  // namespace dh_vlm
