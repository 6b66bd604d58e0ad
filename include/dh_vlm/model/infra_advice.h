// The infrastructure model's text advice T_inf: the struct, its fixed text form and the parser
// that turns generated text back into the struct (or says why it cannot).
//
// Text form (a fixed contract: the QA generator writes exactly this, the model is trained on
// it, the parser reads it):
//   line 1: "advice: <one sentence>"
//   line 2: "waypoints: (x1, y1) (x2, y2) ... (x10, y10)"
// kAdviceWaypoints pairs, metres, vehicle_lidar at the vehicle stamp, kAdviceDt apart; the
// writer prints one decimal, the parser accepts any decimal number. Trailing blank lines and
// a trailing '\r' per line are tolerated; anything else is rejected with a reason: a missing
// line or prefix, an empty sentence, a wrong number of pairs, a number that does not parse,
// a non-finite number, |coordinate| > kAdviceMaxCoordinate, extra lines.
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

namespace dh_vlm
{
namespace model
{
constexpr int kAdviceWaypoints = 10;
constexpr double kAdviceDt = 0.5;               // s between waypoints
constexpr double kAdviceMaxCoordinate = 200.0;  // m

// Mirrors msg/InfraAdvice.msg (text, suggested waypoints, their step) in the core.
struct InfraAdvice
{
  std::string text;                        // the sentence (without "advice: ")
  std::vector<Eigen::Vector2d> waypoints;  // kAdviceWaypoints points (m, vehicle_lidar at the vehicle stamp)
  double dt = kAdviceDt;                   // s
};

// The two-line text form (no trailing newline). Throws dh_vlm::Error naming the field when
// the advice cannot be written in the form (a newline in the text, a wrong waypoint count, a
// non-finite or out-of-range coordinate), so that the writer never emits what the parser rejects.
std::string formatAdvice(const InfraAdvice& advice);

struct AdviceParseResult
{
  bool ok = false;
  InfraAdvice advice;  // valid when ok
  std::string error;   // reason when !ok, e.g. "line 2: 9 waypoint pairs, expected 10"
};

// Parses the text form (see above).
AdviceParseResult parseAdvice(const std::string& text);

}  // namespace model
}  // namespace dh_vlm
