// Rectangular assignment with forbidden pairs: forbidden pairs are priced above any allowed
// matching so that the dense O(n^2 m) shortest-augmenting-path solver first maximises the
// number of allowed pairs and then minimises their cost; forbidden pairs are dropped after.
#include "dh_vlm/perception/assignment.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
// Dense solver for n <= m: every row gets a column. a is n x m, row-major access a(i, j).
// Potentials u, v and the augmenting-path bookkeeping follow the classic formulation with a
// virtual column 0 (indices shifted by one).
std::vector<int> solveDense(const Eigen::MatrixXd& a)
{
  const int n = static_cast<int>(a.rows());
  const int m = static_cast<int>(a.cols());
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> u(n + 1, 0.0), v(m + 1, 0.0), min_v(m + 1);
  std::vector<int> p(m + 1, 0), way(m + 1, 0);
  std::vector<char> used(m + 1);
  for (int i = 1; i <= n; ++i)
  {
    p[0] = i;
    int j0 = 0;
    std::fill(min_v.begin(), min_v.end(), inf);
    std::fill(used.begin(), used.end(), 0);
    do
    {
      used[j0] = 1;
      const int i0 = p[j0];
      double delta = inf;
      int j1 = 0;
      for (int j = 1; j <= m; ++j)
      {
        if (used[j])
        {
          continue;
        }
        const double cur = a(i0 - 1, j - 1) - u[i0] - v[j];
        if (cur < min_v[j])
        {
          min_v[j] = cur;
          way[j] = j0;
        }
        if (min_v[j] < delta)
        {
          delta = min_v[j];
          j1 = j;
        }
      }
      for (int j = 0; j <= m; ++j)
      {
        if (used[j])
        {
          u[p[j]] += delta;
          v[j] -= delta;
        }
        else
        {
          min_v[j] -= delta;
        }
      }
      j0 = j1;
    } while (p[j0] != 0);
    do
    {
      const int j1 = way[j0];
      p[j0] = p[j1];
      j0 = j1;
    } while (j0 != 0);
  }
  std::vector<int> row_to_col(n, -1);
  for (int j = 1; j <= m; ++j)
  {
    if (p[j] != 0)
    {
      row_to_col[p[j] - 1] = j - 1;
    }
  }
  return row_to_col;
}

}  // namespace

namespace
{
// The solver on one matrix as a whole (the dense formulation above).
Assignment solveWhole(const Eigen::MatrixXd& cost, double max_cost)
{
  const int rows = static_cast<int>(cost.rows());
  const int cols = static_cast<int>(cost.cols());
  Assignment result;
  result.row_to_col.assign(rows, -1);
  result.col_to_row.assign(cols, -1);
  if (rows == 0 || cols == 0)
  {
    return result;
  }
  auto allowed = [&](int r, int c)
  {
    const double x = cost(r, c);
    return std::isfinite(x) && !(x > max_cost);
  };
  double lo = std::numeric_limits<double>::infinity();
  double hi = -std::numeric_limits<double>::infinity();
  for (int r = 0; r < rows; ++r)
  {
    for (int c = 0; c < cols; ++c)
    {
      if (allowed(r, c))
      {
        lo = std::min(lo, cost(r, c));
        hi = std::max(hi, cost(r, c));
      }
    }
  }
  if (!std::isfinite(lo))
  {
    return result;  // every pair forbidden
  }
  // Shifted costs lie in [0, range]; any matching of allowed pairs costs at most k * range with
  // k = min(rows, cols), so one forbidden pair (price > k * range) is worse than all of them.
  const bool transpose = rows > cols;
  const int n = transpose ? cols : rows;
  const int m = transpose ? rows : cols;
  const double range = hi - lo;
  const double forbidden_price = (range + 1.0) * (n + 1);
  Eigen::MatrixXd a(n, m);
  for (int i = 0; i < n; ++i)
  {
    for (int j = 0; j < m; ++j)
    {
      const int r = transpose ? j : i;
      const int c = transpose ? i : j;
      a(i, j) = allowed(r, c) ? cost(r, c) - lo : forbidden_price;
    }
  }
  const std::vector<int> assigned = solveDense(a);
  for (int i = 0; i < n; ++i)
  {
    const int j = assigned[i];
    if (j < 0)
    {
      continue;
    }
    const int r = transpose ? j : i;
    const int c = transpose ? i : j;
    if (!allowed(r, c))
    {
      continue;
    }
    result.row_to_col[r] = c;
    result.col_to_row[c] = r;
    result.total_cost += cost(r, c);
    ++result.size;
  }
  return result;
}

}  // namespace

Assignment solveAssignment(const Eigen::MatrixXd& cost, double max_cost)
{
  // Gated costs are sparse (the fusion's 100 x 100 has a few allowed pairs per row): the
  // matching splits into the connected components of the allowed pairs, each solved on its
  // own small matrix. Maximum pairs then minimum cost is a sum over components, so the result
  // is the same optimum as the whole matrix gives.
  const int rows = static_cast<int>(cost.rows());
  const int cols = static_cast<int>(cost.cols());
  if (rows * static_cast<long>(cols) <= 16)
  {
    return solveWhole(cost, max_cost);
  }
  std::vector<int> parent(rows + cols);
  for (int k = 0; k < rows + cols; ++k)
  {
    parent[k] = k;
  }
  auto find = [&](int k)
  {
    while (parent[k] != k)
    {
      parent[k] = parent[parent[k]];
      k = parent[k];
    }
    return k;
  };
  for (int r = 0; r < rows; ++r)
  {
    for (int c = 0; c < cols; ++c)
    {
      const double x = cost(r, c);
      if (std::isfinite(x) && !(x > max_cost))
      {
        const int a = find(r), b = find(rows + c);
        if (a != b)
        {
          parent[a] = b;
        }
      }
    }
  }
  std::vector<std::vector<int>> comp_rows(rows + cols), comp_cols(rows + cols);
  for (int r = 0; r < rows; ++r)
  {
    comp_rows[find(r)].push_back(r);
  }
  for (int c = 0; c < cols; ++c)
  {
    comp_cols[find(rows + c)].push_back(c);
  }
  Assignment result;
  result.row_to_col.assign(rows, -1);
  result.col_to_row.assign(cols, -1);
  for (int k = 0; k < rows + cols; ++k)
  {
    const std::vector<int>& rs = comp_rows[k];
    const std::vector<int>& cs = comp_cols[k];
    if (rs.empty() || cs.empty())
    {
      continue;  // a row or column without any allowed pair
    }
    Eigen::MatrixXd sub(rs.size(), cs.size());
    for (std::size_t i = 0; i < rs.size(); ++i)
    {
      for (std::size_t j = 0; j < cs.size(); ++j)
      {
        sub(i, j) = cost(rs[i], cs[j]);
      }
    }
    const Assignment part = solveWhole(sub, max_cost);
    for (std::size_t i = 0; i < rs.size(); ++i)
    {
      const int j = part.row_to_col[i];
      if (j >= 0)
      {
        result.row_to_col[rs[i]] = cs[j];
        result.col_to_row[cs[j]] = rs[i];
      }
    }
    result.total_cost += part.total_cost;
    result.size += part.size;
  }
  return result;
}

}  // namespace perception
}  // namespace dh_vlm
