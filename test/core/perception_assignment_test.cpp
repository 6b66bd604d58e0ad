// Assignment solver against exhaustive search on random matrices: square and rectangular both
// ways, forbidden pairs (inf, NaN, above max_cost), empty and fully forbidden matrices.
#include "dh_vlm/perception/assignment.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

namespace dh_vlm
{
namespace perception
{
namespace
{
struct Best
{
  int size = 0;
  double cost = 0.0;
};

bool allowedPair(double x, double max_cost)
{
  return std::isfinite(x) && x <= max_cost;
}

// Every partial matching over allowed pairs: rows choose a free column or none.
void search(const Eigen::MatrixXd& cost, double max_cost, int row, std::vector<char>& col_used, int size, double sum,
            Best& best)
{
  if (row == cost.rows())
  {
    if (size > best.size || (size == best.size && sum < best.cost))
    {
      best.size = size;
      best.cost = sum;
    }
    return;
  }
  search(cost, max_cost, row + 1, col_used, size, sum, best);
  for (int c = 0; c < cost.cols(); ++c)
  {
    if (!col_used[c] && allowedPair(cost(row, c), max_cost))
    {
      col_used[c] = 1;
      search(cost, max_cost, row + 1, col_used, size + 1, sum + cost(row, c), best);
      col_used[c] = 0;
    }
  }
}

Best bruteForce(const Eigen::MatrixXd& cost, double max_cost)
{
  Best best;
  std::vector<char> col_used(cost.cols(), 0);
  search(cost, max_cost, 0, col_used, 0, 0.0, best);
  return best;
}

void expectConsistent(const Eigen::MatrixXd& cost, double max_cost, const Assignment& a)
{
  ASSERT_EQ(a.row_to_col.size(), static_cast<std::size_t>(cost.rows()));
  ASSERT_EQ(a.col_to_row.size(), static_cast<std::size_t>(cost.cols()));
  int size = 0;
  double sum = 0.0;
  for (int r = 0; r < cost.rows(); ++r)
  {
    const int c = a.row_to_col[r];
    if (c < 0)
    {
      continue;
    }
    ASSERT_LT(c, cost.cols());
    EXPECT_EQ(a.col_to_row[c], r);
    EXPECT_TRUE(allowedPair(cost(r, c), max_cost)) << "forbidden pair " << r << "," << c;
    ++size;
    sum += cost(r, c);
  }
  EXPECT_EQ(size, a.size);
  EXPECT_NEAR(sum, a.total_cost, 1e-9);
}

TEST(Assignment, MatchesBruteForceOnRandomMatrices)
{
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> dim(0, 6);
  std::uniform_real_distribution<double> value(-5.0, 20.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double inf = std::numeric_limits<double>::infinity();
  for (int trial = 0; trial < 3000; ++trial)
  {
    const int rows = dim(rng);
    const int cols = dim(rng);
    const double forbidden_share = unit(rng) * 0.7;
    const bool integer_costs = trial % 3 == 0;  // many ties
    Eigen::MatrixXd cost(rows, cols);
    for (int r = 0; r < rows; ++r)
    {
      for (int c = 0; c < cols; ++c)
      {
        const double u = unit(rng);
        if (u < forbidden_share * 0.8)
        {
          cost(r, c) = inf;
        }
        else if (u < forbidden_share)
        {
          cost(r, c) = std::numeric_limits<double>::quiet_NaN();
        }
        else
        {
          cost(r, c) = integer_costs ? std::round(value(rng) / 5.0) : value(rng);
        }
      }
    }
    const double max_cost = trial % 4 == 0 ? 10.0 : inf;
    const Assignment a = solveAssignment(cost, max_cost);
    const Best best = bruteForce(cost, max_cost);
    SCOPED_TRACE("trial " + std::to_string(trial) + " " + std::to_string(rows) + "x" + std::to_string(cols));
    expectConsistent(cost, max_cost, a);
    EXPECT_EQ(a.size, best.size);
    EXPECT_NEAR(a.total_cost, best.cost, 1e-9);
  }
}

TEST(Assignment, EmptyAndAllForbidden)
{
  const Assignment empty_rows = solveAssignment(Eigen::MatrixXd(0, 4));
  EXPECT_EQ(empty_rows.size, 0);
  EXPECT_EQ(empty_rows.col_to_row, std::vector<int>(4, -1));
  const Assignment empty_cols = solveAssignment(Eigen::MatrixXd(3, 0));
  EXPECT_EQ(empty_cols.row_to_col, std::vector<int>(3, -1));
  const Eigen::MatrixXd all_inf = Eigen::MatrixXd::Constant(3, 2, std::numeric_limits<double>::infinity());
  const Assignment none = solveAssignment(all_inf);
  EXPECT_EQ(none.size, 0);
  EXPECT_EQ(none.total_cost, 0.0);
}

TEST(Assignment, PrefersMorePairsOverCheaperFewer)
{
  // Row 0 alone on column 0 is cheapest, but then row 1 (only allowed on column 0) is left out.
  Eigen::MatrixXd cost(2, 2);
  const double inf = std::numeric_limits<double>::infinity();
  cost << 0.1, 5.0, 1.0, inf;
  const Assignment a = solveAssignment(cost);
  EXPECT_EQ(a.size, 2);
  EXPECT_EQ(a.row_to_col[0], 1);
  EXPECT_EQ(a.row_to_col[1], 0);
  EXPECT_DOUBLE_EQ(a.total_cost, 6.0);
}

TEST(Assignment, LargeRectangularMatchesTransposed)
{
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> value(0.0, 100.0);
  Eigen::MatrixXd cost(40, 70);
  for (int r = 0; r < cost.rows(); ++r)
  {
    for (int c = 0; c < cost.cols(); ++c)
    {
      cost(r, c) = value(rng) < 30.0 ? std::numeric_limits<double>::infinity() : value(rng);
    }
  }
  const Assignment a = solveAssignment(cost);
  const Assignment t = solveAssignment(cost.transpose());
  expectConsistent(cost, std::numeric_limits<double>::infinity(), a);
  EXPECT_EQ(a.size, t.size);
  EXPECT_NEAR(a.total_cost, t.total_cost, 1e-9);
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
