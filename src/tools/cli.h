// cli.h: the command-line conventions every tool shares, on top of CLI11. `--help` prints the
// flags with their descriptions and exits 0; an unknown flag, a missing or malformed value or a
// value out of range prints "TOOL: error: MESSAGE" (CLI11's message names the flag) and exits
// kUsageError, so that scripts can tell a bad command line from a failed run (exit 1).
// Header-only: every src/tools/*.cpp is built as an executable.
#pragma once

#include <CLI/CLI.hpp>

#include <iostream>
#include <limits>
#include <optional>
#include <string>
#include <vector>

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

}  // namespace tools
}  // namespace dh_vlm
