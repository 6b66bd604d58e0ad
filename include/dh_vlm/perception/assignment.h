// Optimal rectangular assignment (shortest augmenting paths with potentials, the
// Jonker-Volgenant / Hungarian family) with forbidden pairs. Used by the tracker and by the
// V2X query fusion to pair detections under distance gates.
#pragma once

#include <Eigen/Core>

#include <limits>
#include <vector>

namespace dh_vlm
{
namespace perception
{
struct Assignment
{
  // row_to_col[r] = the column assigned to row r, or -1 when row r stays unassigned.
  std::vector<int> row_to_col;
  // col_to_row[c] = the row assigned to column c, or -1.
  std::vector<int> col_to_row;
  // Sum of the costs of the assigned pairs (0 when nothing is assigned).
  double total_cost = 0.0;
  // Number of assigned pairs.
  int size = 0;
};

// Solves min-cost assignment on a rows x cols cost matrix, rows != cols allowed (either way),
// empty allowed. A pair is forbidden when its cost is not finite (inf or NaN) or above
// max_cost. Among all matchings that use only allowed pairs the solver returns one with the
// largest number of pairs and, among those, the smallest total cost: a gated tracker wants
// every detection inside a gate to be used, not the cheapest (empty) matching.
Assignment solveAssignment(const Eigen::MatrixXd& cost, double max_cost = std::numeric_limits<double>::infinity());

}  // namespace perception
}  // namespace dh_vlm
