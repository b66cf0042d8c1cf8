// A QPBackend's step in the core (safetyfilter/backends/qp.py, _BoundQP, is the reference and documents every
// rule): the QP's bounds built into the backend's own arrays (and the solver adapter's, where it has a layout of
// its own), the compact gathering of the rows that have a bound, and the check of the returned solution. The
// solve itself goes through the solver's own API in Python, between build() and take(). Inequality mode only;
// every path that is not "the solution meets its rows" (infeasible, a solver error, a malformed or inaccurate
// solution) is handed back to Python, which resumes _BoundQP from exactly this state.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "laws.hpp"
#include "rows.hpp"

namespace sfcore {

// The arrays of one bound QPBackend (pointers into numpy arrays the Python side owns and keeps alive).
struct QPArrays {
  double *upper = nullptr, *lower = nullptr;  // nb + rows: the bounds of [du; A du] (backend's layout)
  double* Ac = nullptr;                       // compact: the gathered rows (rows, nu)
  double* rows_full = nullptr;                // compact: bound - z_nom on every row (m)
  unsigned char* select = nullptr;            // compact: the rows in the QP (m)
  double *solver_upper = nullptr, *solver_lower = nullptr;  // the adapter's clipped copies (daqp), or null
  unsigned char* written = nullptr;           // the adapter's flag: its copies hold this step's bounds
  unsigned char* fresh = nullptr;             // the backend's flag: the core checked this step's solution
  double* violation = nullptr;                // the backend's violation of that solution
  int rows = 0;                               // the QP's rows (compact: the block's capacity)
};

struct QPConfig {
  int m = 0, nu = 0, nb = 0;  // rows, inputs, simple bounds (nu with input bounds, else 0)
  bool compact = false, two_sided = false;  // two_sided: lower is not all -inf (input bounds)
  bool solver_two_sided = false;            // the adapter passes its lower bounds too
  double tol = 1e-6;                        // QPBackend.check_tol
  double solver_inf = 1e30;                 // the adapter's infinity (daqp's DAQP_INF)
  int max_rounds = 4;                       // analytic.MAX_ROUNDS
};

class QPStage {
 public:
  QPStage(const QPConfig& c, const QPArrays& a, const double* u_lo, const double* u_hi)
      : c_(c), a_(a), u_lo_(u_lo, u_lo + c.nu), u_hi_(u_hi, u_hi + c.nu) {
    plain_ = !(c.compact || c.nb > 0);
    const int n = c.nb + a.rows;
    small_ = (c.two_sided ? 2 * n : n) <= 64;  // _BoundQP._small: max over a list, else ndarray.max
    idx_.assign(c.m, 0);
    crossed_.assign(c.m, 0);
    t_.assign(std::max(n, c.m), 0.0);
    res_.assign(c.two_sided ? 2 * n : n, 0.0);
    x_.assign(c.nu, 0.0);
  }

  bool plain() const { return plain_; }
  int rounds() const { return rounds_; }

  // _fill_bounds: this step's rows and bounds in du. false: more rows have a bound than the compact block holds
  // (Python's path rebuilds it), nothing written to the solver's arrays.
  bool build(const double* A, const double* z_nom, const double* u_nom, Law& law, LawOut& out) {
    rounds_ = 0;
    A_ = A;
    u_nom_ = u_nom;
    if (c_.compact) {
      law.fill_rows(out, a_.rows_full);  // (not the law's bound itself: Python reads it through fill_bound)
      std::copy(out.active, out.active + c_.m, a_.select);  // (0 or 1: the law writes them as bools)
      if (!gather()) return false;
    } else {
      const double* bound = law.fill_bound(out);
      bound_ = bound;
      double* rows = a_.upper + c_.nb;
      for (int i = 0; i < c_.m; ++i) rows[i] = bound[i] - z_nom[i];
    }
    for (int j = 0; j < c_.nb; ++j) {
      a_.upper[j] = u_hi_[j] - u_nom[j];
      a_.lower[j] = u_lo_[j] - u_nom[j];
    }
    write_solver();
    return true;
  }

  // After the solver returned x (nu,): 1 solve again (compact: rows crossed their guard, now in the QP);
  // 0 x meets the QP (violation() <= tol), u = u_nom + x written (clipped into the bounds); -1 Python resumes
  // (x not finite, inaccurate, or the crossed rows do not fit the block).
  int take(const double* x, std::ptrdiff_t stride, double* u, const double* b) {
    for (int j = 0; j < c_.nu; ++j) x_[j] = x[j * stride];
    const double* xv = x_.data();
    if (c_.compact) {
      // (after MAX_ROUNDS rounds the solution is checked all the same: rows it still pushes past their guard
      // are Python's, whose _solve_hard says so in the detail)
      const int crossed = add_crossed(xv);
      if (crossed < 0) return -1;
      if (crossed > 0) {
        gather();
        write_solver();
        ++rounds_;
        return 1;
      }
    }
    double v;
    if (plain_) {
      v = check_command(xv, u, b);
    } else {
      v = check(c_.compact ? a_.Ac : A_, xv);
      for (int j = 0; j < c_.nu; ++j) u[j] = u_nom_[j] + xv[j];
    }
    violation_ = v;
    if (!(v <= c_.tol)) return -1;  // inaccurate, or NaN: _BoundQP._inaccurate / its fallback
    if (v > 0.0 && c_.nb > 0)
      for (int j = 0; j < c_.nu; ++j) u[j] = std::min(std::max(u[j], u_lo_[j]), u_hi_[j]);
    if (a_.fresh != nullptr) *a_.fresh = 1;
    if (a_.violation != nullptr) *a_.violation = v;
    return 0;
  }

  double violation() const { return violation_; }

 private:
  // the selected rows into Ac and the rows' bounds; the slots left free get no bound (_BoundQP._gather)
  bool gather() {
    int k = 0;
    int* idx = idx_.data();
    for_each_flagged(a_.select, c_.m, [&](int i) { idx[k++] = i; });
    k_ = k;
    if (k > a_.rows) return false;
    double* up = a_.upper + c_.nb;
    const int nu = c_.nu;
    for (int r = 0; r < k; ++r) {
      const int i = idx_[r];
      const double* src = A_ + static_cast<std::ptrdiff_t>(i) * nu;
      std::copy(src, src + nu, a_.Ac + static_cast<std::ptrdiff_t>(r) * nu);
      up[r] = a_.rows_full[i];
    }
    for (int r = k; r < a_.rows; ++r) up[r] = kInf;
    return true;
  }

  // _BoundQP._add_crossed: the rows outside the compacted QP that du = x pushes past their bound. Returns how
  // many (selected now), or -1 when they would not fit the block (Python rebuilds it) or MAX_ROUNDS rounds are
  // done (nothing selected then). Branch-free: which rows have z - bound above or below tol is random.
  int add_crossed(const double* x) {
    const double tol = c_.tol;
    const double* rows = a_.rows_full;
    const unsigned char* select = a_.select;
    int* crossed_at = crossed_.data();
    const int m = c_.m, nu = c_.nu;
    int crossed = 0, i = 0;
#if defined(__SSE2__)
    // z = A_i x as rows_times computes it (the same bits), four rows at a time, tested as they come
    const __m128d vtol = _mm_set1_pd(tol);
    for (; i + 4 <= m; i += 4) {
      __m128d s01, s23;
      four_rows_times(A_, i, nu, x, s01, s23);
      const int over = _mm_movemask_pd(_mm_cmpgt_pd(_mm_sub_pd(s01, _mm_loadu_pd(rows + i)), vtol)) |
                       (_mm_movemask_pd(_mm_cmpgt_pd(_mm_sub_pd(s23, _mm_loadu_pd(rows + i + 2)), vtol)) << 2);
      if (over == 0) continue;
      for (int r = 0; r < 4; ++r) {
        crossed_at[crossed] = i + r;
        crossed += ((over >> r) & 1) & (select[i + r] == 0);
      }
    }
#endif
    for (; i < m; ++i) {
      const double* a = A_ + static_cast<std::ptrdiff_t>(i) * nu;
      double z = 0.0;
      for (int j = 0; j < nu; ++j) z += a[j] * x[j];
      crossed_at[crossed] = i;
      crossed += (z - rows[i] > tol) & (select[i] == 0);
    }
    if (crossed == 0) return 0;
    if (k_ + crossed > a_.rows || rounds_ == c_.max_rounds) return -1;
    for (int r = 0; r < crossed; ++r) a_.select[crossed_at[r]] = 1;
    return crossed;
  }

  // the adapter's own copies of the bounds, clipped to its infinity (DaqpSolver.solve)
  void write_solver() {
    if (a_.solver_upper == nullptr) return;
    const int n = c_.nb + a_.rows;
    for (int i = 0; i < n; ++i) a_.solver_upper[i] = std::min(a_.upper[i], c_.solver_inf);
    if (c_.solver_two_sided)
      for (int i = 0; i < n; ++i) a_.solver_lower[i] = std::max(a_.lower[i], -c_.solver_inf);
    if (a_.written != nullptr) *a_.written = 1;
  }

  // max as Python's max() over a list (a NaN is kept only where it comes first) or as ndarray.max (NaN wins)
  double reduce(const double* t, int n) const {
    if (n == 0) return -kInf;
    double v = t[0];
    if (small_) {
      for (int i = 1; i < n; ++i)
        if (t[i] > v) v = t[i];
      return v;
    }
    for (int i = 1; i < n; ++i) {
      if (std::isnan(t[i]) || std::isnan(v)) return std::numeric_limits<double>::quiet_NaN();
      if (t[i] > v) v = t[i];
    }
    return v;
  }

  // _BoundQP._check_command (the plain QP): u = u_nom + x; the largest A u + b - bound over the rows
  double check_command(const double* x, double* u, const double* b) {
    double sx = 0.0;
    for (int j = 0; j < c_.nu; ++j) {
      sx += x[j];
      u[j] = u_nom_[j] + x[j];
    }
    if (sx - sx != 0.0) return std::numeric_limits<double>::quiet_NaN();
    for (int i = 0; i < c_.m; ++i) {
      const double* a = A_ + static_cast<std::ptrdiff_t>(i) * c_.nu;
      double z = 0.0;
      for (int j = 0; j < c_.nu; ++j) z += a[j] * u[j];
      t_[i] = z + b[i] - bound_[i];
    }
    return reduce(t_.data(), c_.m);
  }

  // _BoundQP._check: the largest violation of du = x against lower <= [du; A du] <= upper
  double check(const double* A, const double* x) {
    const int nb = c_.nb, n = nb + a_.rows, nu = c_.nu;
    if (small_) {
      double sx = 0.0;
      for (int j = 0; j < nu; ++j) sx += x[j];
      if (sx - sx != 0.0) return std::numeric_limits<double>::quiet_NaN();
    } else {
      double xx = 0.0;
      for (int j = 0; j < nu; ++j) xx += x[j] * x[j];
      if (!std::isfinite(xx)) return std::numeric_limits<double>::quiet_NaN();
    }
    for (int i = 0; i < n; ++i) {
      double t;
      if (i < nb) {
        t = x[i];
      } else {
        const double* a = A + static_cast<std::ptrdiff_t>(i - nb) * nu;
        t = 0.0;
        for (int j = 0; j < nu; ++j) t += a[j] * x[j];
      }
      res_[i] = t - a_.upper[i];
      if (c_.two_sided) res_[n + i] = a_.lower[i] - t;
    }
    return reduce(res_.data(), static_cast<int>(res_.size()));
  }

  static constexpr double kInf = std::numeric_limits<double>::infinity();
  QPConfig c_;
  QPArrays a_;
  std::vector<double> u_lo_, u_hi_;
  bool plain_ = false, small_ = true;
  const double *A_ = nullptr, *u_nom_ = nullptr, *bound_ = nullptr;
  int k_ = 0;             // the rows in the compacted block
  std::vector<int> idx_, crossed_;
  std::vector<double> t_, res_, x_;
  int rounds_ = 0;
  double violation_ = 0.0;
};

}  // namespace sfcore
