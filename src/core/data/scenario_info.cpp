// ROOT/scenario-info.json (scenario_info.h).
#include "dh_vlm/data/scenario_info.h"

#include "dh_vlm/common/error.h"
#include "json_util.h"

namespace dh_vlm
{
namespace data
{
namespace
{
constexpr const char* kFormat = "dh_vlm_scenario_info";
constexpr int kVersion = 1;

std::string infoPath(const std::string& root)
{
  return root + "/" + kScenarioInfoFileName;
}
}  // namespace

void writeScenarioInfo(const std::string& root, const ScenarioInfo& info)
{
  detail::Json j;
  j["format"] = kFormat;
  j["version"] = kVersion;
  detail::Json seqs = detail::Json::object();
  for (const auto& [id, s] : info)
  {
    seqs[id] = {{"scenario", s.scenario}, {"control", s.control}, {"lanes", s.lanes}};
  }
  j["sequences"] = seqs;
  detail::writeJsonFile(infoPath(root), j);
}

std::optional<ScenarioInfo> readScenarioInfo(const std::string& root)
{
  const std::string path = infoPath(root);
  if (!detail::fileExists(path))
  {
    return std::nullopt;
  }
  const detail::Json j = detail::readJsonFile(path);
  if (detail::stringAt(j, "format", path, "") != kFormat)
  {
    throw Error(path, "format", std::string("expected \"") + kFormat + "\"");
  }
  const int version = detail::toInt(detail::member(j, "version", path, ""), path, "version");
  if (version != kVersion)
  {
    throw Error(
        path, "version",
        "unsupported version " + std::to_string(version) + " (this build reads " + std::to_string(kVersion) + ")");
  }
  const detail::Json& seqs = detail::member(j, "sequences", path, "");
  if (!seqs.is_object())
  {
    throw Error(path, "sequences", "expected an object of sequence id -> scenario");
  }
  ScenarioInfo info;
  for (auto it = seqs.begin(); it != seqs.end(); ++it)
  {
    const std::string field = detail::joinField("sequences", it.key());
    SequenceScenario s;
    s.scenario = detail::optionalStringAt(it.value(), "scenario", path, field);
    s.control = detail::optionalStringAt(it.value(), "control", path, field, "unknown");
    if (s.control != "signal" && s.control != "all_way_stop" && s.control != "unknown")
    {
      throw Error(path, detail::joinField(field, "control"),
                  "expected signal, all_way_stop or unknown, got '" + s.control + "'");
    }
    if (detail::hasMember(it.value(), "lanes"))
    {
      s.lanes = detail::toInt(it.value()["lanes"], path, detail::joinField(field, "lanes"));
    }
    info[it.key()] = s;
  }
  return info;
}

}  // namespace data
}  // namespace dh_vlm
