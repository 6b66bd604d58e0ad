// make_qa: the cooperation-oriented QA set (include/dh_vlm/dataset/qa.h) of a sample set
// written by build_dataset, as JSON lines; statistics per question type on stdout.
#include "cli.h"
#include "dh_vlm/dataset/qa.h"
#include "dh_vlm/dataset/sample_io.h"

#include <chrono>
#include <cstdio>
#include <iostream>
#include <string>

int main(int argc, char** argv)
{
  using dh_vlm::tools::integerIn;
  std::string dataset;
  std::string out;
  dh_vlm::dataset::QaOptions o;
  CLI::App app{
      "Writes the cooperation-oriented QA set of a sample set (build_dataset output) as JSON lines. "
      "Deterministic: equal arguments give byte-identical output.",
      "make_qa"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--dataset", dataset, "sample set folder written by build_dataset")->required();
  app.add_option("--out", out, "output file (JSON lines)")->required();
  app.add_option("--stride", o.stride, "questions for every N-th sample of a sequence, at least 1")
      ->check(integerIn(1))
      ->capture_default_str();
  app.add_option("--max-candidates", o.max_candidates, "counterfactual trajectories per sample, at least 1")
      ->check(integerIn(1, 32))
      ->capture_default_str();
  bool stats_json = false;
  app.add_flag("--stats-json", stats_json, "print the statistics as one JSON line instead of a table");
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  try
  {
    const auto t0 = std::chrono::steady_clock::now();
    const dh_vlm::dataset::SampleSet set(dataset);
    const auto st = dh_vlm::dataset::writeQaSet(set, out, o,
                                                [](std::size_t done, std::size_t total)
                                                {
                                                  std::fprintf(stderr, "\r%zu / %zu sequences", done, total);
                                                  if (done == total)
                                                    std::fprintf(stderr, "\n");
                                                });
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (stats_json)
    {
      nlohmann::json j;
      j["records"] = st.records;
      j["samples"] = st.samples;
      j["no_recommendation"] = st.no_recommendation;
      j["expert_collides"] = st.expert_collides;
      j["seconds"] = secs;
      for (const auto& type : dh_vlm::dataset::qaTypes())
      {
        const auto it = st.per_type.find(type);
        j["per_type"][type] = it == st.per_type.end() ? 0 : it->second;
      }
      std::cout << j.dump() << std::endl;
    }
    else
    {
      std::printf("%-20s %8s %12s\n", "type", "pairs", "answer chars");
      for (const auto& type : dh_vlm::dataset::qaTypes())
      {
        const auto it = st.per_type.find(type);
        const auto ch = st.answer_chars.find(type);
        std::printf("%-20s %8zu %12.0f\n", type.c_str(), it == st.per_type.end() ? 0 : it->second,
                    ch == st.answer_chars.end() ? 0.0 : ch->second);
      }
      std::printf("%-20s %8zu\n", "total", st.records);
      std::printf(
          "from %zu samples (%zu without a recommendation, %zu of them because the expert's own future "
          "collides under the rule) in %.1f s -> %s\n",
          st.samples, st.no_recommendation, st.expert_collides, secs, out.c_str());
    }
  }
  catch (const std::exception& e)
  {
    std::cerr << "make_qa: " << dh_vlm::tools::flagMessage(e, {{"stride", "--stride"}}) << std::endl;
    return 1;
  }
  return 0;
}
