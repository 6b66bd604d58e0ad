// Helpers shared by the data-layer tests: a scratch folder removed at the end of each test,
// small file writers, and a matcher for dh_vlm::Error messages.
#pragma once

#include <gtest/gtest.h>

#include "dh_vlm/common/error.h"

#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

namespace dh_vlm_test
{
class ScratchDir
{
public:
  ScratchDir()
  {
    static std::atomic<int> counter{0};
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    const std::string name = info != nullptr ? std::string(info->test_suite_name()) + "_" + info->name() : "data";
    path_ = std::filesystem::temp_directory_path() /
            ("dh_vlm_" + name + "_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir()
  {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string str() const
  {
    return path_.string();
  }
  std::string file(const std::string& relative) const
  {
    return (path_ / relative).string();
  }

private:
  std::filesystem::path path_;
};

inline void writeText(const std::string& path, const std::string& text)
{
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  std::ofstream out(path, std::ios::binary);
  out << text;
}

inline std::string readText(const std::string& path)
{
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// Runs fn, expects a dh_vlm::Error whose message contains every given part.
inline void expectError(const std::function<void()>& fn, const std::vector<std::string>& parts)
{
  try
  {
    fn();
  }
  catch (const dh_vlm::Error& e)
  {
    const std::string what = e.what();
    for (const auto& part : parts)
      EXPECT_NE(what.find(part), std::string::npos) << "message \"" << what << "\" lacks \"" << part << "\"";
    return;
  }
  catch (const std::exception& e)
  {
    ADD_FAILURE() << "expected dh_vlm::Error, got std::exception: " << e.what();
    return;
  }
  ADD_FAILURE() << "expected dh_vlm::Error, nothing was thrown";
}

}  // namespace dh_vlm_test
