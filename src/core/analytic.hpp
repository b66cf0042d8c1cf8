// The closed-form correction (14) with its active-set loop, parallel rows and strict priority outside the set
// (safetyfilter/backends/analytic.py: AnalyticBackend documents every rule; the numpy engine is the reference).
// Every buffer is sized at construction: a step allocates nothing.
#pragma once

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <string>
#include <vector>

#include "laws.hpp"

namespace sfcore {

enum Status : int { OK = 0, CORRECTED = 1, OVERCONSTRAINED = 2, RELAXED = 3, INACCURATE = 4, FALLBACK = 5,
                    RECOVERING = 6 };

using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using MatMap = Eigen::Map<RowMatrix>;
using VecMap = Eigen::Map<Eigen::VectorXd>;

// What the backend reads: z = A u + b on every row, the law's outputs (LawResult), u_nom.
struct Problem {
  const double* A;  // (m, nu) row-major
  const double* b;
  const double* z_nom;
  const double* u_nom;
  LawOut* law;
  Law* kernel;
};

class Analytic {
 public:
  Analytic(int m, int nu, double rcond)
      : m_(m), nu_(nu), rcond_(rcond), du_(nu), du_v_(nu), du_h_(nu), zc_(m), target_(m), bound_(m), z_rec_(m),
        K_(m), held_(m), crossed_(m), AK_(m, nu), r_(m), M_(m, m), y_(m), svd_(m, nu, Eigen::ComputeThinU |
        Eigen::ComputeThinV), pad_(m, nu), rpad_(m), idx_(m), kept_(m), norms_(m), order_(m) {
    detail_.reserve(256);
  }

  double violation = 0.0;
  double miss = 0.0;
  bool has_miss = false;
  const std::string& detail() const { return detail_; }

  int solve(const Problem& p, double* u) {
    detail_.clear();
    violation = 0.0;
    has_miss = false;
    LawOut& law = *p.law;
    if (!law.any_binding) {
      std::copy(p.u_nom, p.u_nom + nu_, u);
      return OK;
    }
    if (law.any_violated) {
      std::copy(p.u_nom, p.u_nom + nu_, u);
      return recover(p, u);
    }
    const double* bound = p.kernel->fill_bound(law);
    int status = eq14(p.A, p.z_nom, law.active, law.z, du_);
    for (int j = 0; j < nu_; ++j) u[j] = p.u_nom[j] + du_[j];
    bool other = false;  // another row pushed past its bound by the returned command
    for (int i = 0; i < m_; ++i) {
      zc_[i] = row_dot(p.A, i, u) + p.b[i];
      other = other || (zc_[i] > bound[i] && !law.active[i]);
    }
    if (other) {
      status = correct(p.A, p.z_nom, law.active, law.z, bound, du_, status);
      for (int j = 0; j < nu_; ++j) u[j] = p.u_nom[j] + du_[j];
      return status;
    }
    double worst;
    if (row_ >= 0) {
      worst = zc_[row_] - law.zhat[row_];
    } else {
      worst = -kInf;
      for (int i = 0; i < m_; ++i)
        if (law.active[i]) worst = std::max(worst, zc_[i] - law.zhat[i]);
    }
    miss = worst > 0.0 ? worst : 0.0;
    has_miss = true;
    return status;
  }

 private:
  double row_dot(const double* A, int i, const double* x) const {
    const double* a = A + static_cast<std::ptrdiff_t>(i) * nu_;
    double s = 0.0;
    for (int j = 0; j < nu_; ++j) s += a[j] * x[j];
    return s;
  }

  // (14) over the rows K: du and its status; sets violation (and detail if overconstrained)
  int eq14(const double* A, const double* z0, const unsigned char* K, const double* target, Eigen::VectorXd& du) {
    int k = 0;
    for (int i = 0; i < m_; ++i)
      if (K[i]) idx_[k++] = i;
    row_ = -1;
    du.setZero();
    if (k == 0) {
      violation = 0.0;
      return CORRECTED;
    }
    if (k == 1) {
      const int i = row_ = idx_[0];
      const double* a = A + static_cast<std::ptrdiff_t>(i) * nu_;
      const double r = target[i] - z0[i];
      double aa = 0.0;
      for (int j = 0; j < nu_; ++j) aa += a[j] * a[j];
      if (aa > 1e-300) {
        const double step = r / aa;
        violation = std::abs(step * aa - r);
        for (int j = 0; j < nu_; ++j) du[j] = a[j] * step;
        return CORRECTED;
      }
      detail_ = "the active row does not depend on the input (a zero row of A): u = u_nom";
      violation = std::abs(r);
      return OVERCONSTRAINED;
    }
    for (int a = 0; a < k; ++a) {
      const int i = idx_[a];
      for (int j = 0; j < nu_; ++j) AK_(a, j) = A[static_cast<std::ptrdiff_t>(i) * nu_ + j];
      r_[a] = target[i] - z0[i];
    }
    if (k <= nu_ && min_norm(k, du)) {
      violation = residual(k, du, true);
      return CORRECTED;
    }
    if (without_parallel_rows(k, du)) {
      violation = residual(k, du, false);
      return CORRECTED;
    }
    least_squares(k, du);
    violation = residual(k, du, true);
    char buf[200];
    if (k > nu_)
      std::snprintf(buf, sizeof buf, "%d rows to meet with %d inputs", k, nu_);
    else
      std::snprintf(buf, sizeof buf, "the %d rows to meet are rank deficient", k);
    detail_ = buf;
    std::snprintf(buf, sizeof buf, ": least-squares correction, the rows' targets missed by up to %s",
                  g3(violation).c_str());
    detail_ += buf;
    return OVERCONSTRAINED;
  }

  // max |A_K du - r| (or only the excess on rows met as inequalities)
  double residual(int k, const Eigen::VectorXd& du, bool equality) const {
    double worst = 0.0;  // equality: max |res|; inequality: max(0, max res)
    for (int a = 0; a < k; ++a) {
      double res = 0.0;
      for (int j = 0; j < nu_; ++j) res += AK_(a, j) * du[j];
      res -= r_[a];
      worst = std::max(worst, equality ? std::abs(res) : res);
    }
    return worst;
  }

  // A_K^T (A_K A_K^T)^-1 r by Cholesky, false when A_K is rank deficient (AnalyticBackend: rank test)
  bool min_norm(int k, Eigen::VectorXd& du) { return min_norm_rows(k, nullptr, du); }

  bool min_norm_rows(int k, const int* rows, Eigen::VectorXd& du) {
    auto row = [&](int a) { return rows ? rows[a] : a; };
    double scale = -kInf;
    for (int a = 0; a < k; ++a)
      for (int b = 0; b <= a; ++b) {
        double s = 0.0;
        for (int j = 0; j < nu_; ++j) s += AK_(row(a), j) * AK_(row(b), j);
        M_(a, b) = s;
      }
    for (int a = 0; a < k; ++a) scale = std::max(scale, M_(a, a));
    // in-place Cholesky M = L L^T (lower triangle)
    double min_pivot = kInf;
    for (int a = 0; a < k; ++a) {
      double d = M_(a, a);
      for (int c = 0; c < a; ++c) d -= M_(a, c) * M_(a, c);
      if (!(d > 0.0)) return false;
      const double l = std::sqrt(d);
      M_(a, a) = l;
      min_pivot = std::min(min_pivot, l);
      for (int b = a + 1; b < k; ++b) {
        double s = 0.0;
        for (int j = 0; j < nu_; ++j) s += AK_(row(b), j) * AK_(row(a), j);
        for (int c = 0; c < a; ++c) s -= M_(b, c) * M_(a, c);
        M_(b, a) = s / l;
      }
    }
    if (min_pivot * min_pivot <= rcond_ * scale) return false;
    for (int a = 0; a < k; ++a) {  // L L^T y = r
      double s = r_[row(a)];
      for (int c = 0; c < a; ++c) s -= M_(a, c) * y_[c];
      y_[a] = s / M_(a, a);
    }
    for (int a = k - 1; a >= 0; --a) {
      double s = y_[a];
      for (int c = a + 1; c < k; ++c) s -= M_(c, a) * y_[c];
      y_[a] = s / M_(a, a);
    }
    du.setZero();
    for (int a = 0; a < k; ++a)
      for (int j = 0; j < nu_; ++j) du[j] += AK_(row(a), j) * y_[a];
    return true;
  }

  // (14) over the tightest row of each group of parallel rows, if that meets every row
  bool without_parallel_rows(int k, Eigen::VectorXd& du) {
    double min_norm_value = kInf;
    for (int a = 0; a < k; ++a) {
      double s = 0.0;
      for (int j = 0; j < nu_; ++j) s += AK_(a, j) * AK_(a, j);
      norms_[a] = std::sqrt(s);
      min_norm_value = std::min(min_norm_value, norms_[a]);
    }
    if (min_norm_value <= 1e-150) return false;
    std::iota(order_.begin(), order_.begin() + k, 0);
    std::stable_sort(order_.begin(), order_.begin() + k,
                     [&](int a, int b) { return r_[a] / norms_[a] < r_[b] / norms_[b]; });
    int n_kept = 0;
    for (int o = 0; o < k; ++o) {
      const int i = order_[o];
      bool independent = true;
      for (int q = 0; q < n_kept && independent; ++q) {
        const int j = kept_[q];
        double c = 0.0;
        for (int t = 0; t < nu_; ++t) c += (AK_(i, t) / norms_[i]) * (AK_(j, t) / norms_[j]);
        independent = c < 1.0 - 1e-9;
      }
      if (independent) kept_[n_kept++] = i;
    }
    if (n_kept == k || n_kept > nu_) return false;
    std::sort(kept_.begin(), kept_.begin() + n_kept);
    if (!min_norm_rows(n_kept, kept_.data(), du)) return false;
    for (int a = 0; a < k; ++a) {
      double s = 0.0;
      for (int j = 0; j < nu_; ++j) s += AK_(a, j) * du[j];
      if (s > r_[a] + 1e-9 * (1.0 + std::abs(r_[a]))) return false;
    }
    return true;
  }

  // minimum-norm least squares pinv(A_K) r (SVD, relative cutoff rcond), on a zero-padded fixed-size matrix
  void least_squares(int k, Eigen::VectorXd& du) {
    pad_.setZero();
    rpad_.setZero();
    pad_.topRows(k) = AK_.topRows(k);
    rpad_.head(k) = r_.head(k);
    svd_.compute(pad_);
    const auto& s = svd_.singularValues();
    const double cutoff = rcond_ * (s.size() ? s[0] : 0.0);
    du.setZero();
    for (int t = 0; t < s.size(); ++t) {
      if (!(s[t] > cutoff)) continue;
      const double coef = svd_.matrixU().col(t).dot(rpad_) / s[t];
      du += coef * svd_.matrixV().col(t);
    }
  }

  // Rows outside K that du pushes past their bound by more than the tolerance (into crossed_); false if none
  bool crossed(const double* A, const double* z0, const Eigen::VectorXd& du, const std::vector<unsigned char>& K,
               const double* bound) {
    bool any = false;
    for (int i = 0; i < m_; ++i) {
      const double z = row_dot(A, i, du.data()) + z0[i];
      crossed_[i] = !K[i] && z > bound[i] && z - bound[i] > 1e-9 * (1.0 + std::abs(bound[i]));
      any = any || crossed_[i];
    }
    return any;
  }

  int correct(const double* A, const double* z0, const unsigned char* K0, const double* target, const double* bound,
              Eigen::VectorXd& du, int status) {
    std::copy(K0, K0 + m_, K_.begin());
    if (!crossed(A, z0, du, K_, bound)) return status;
    std::copy(target, target + m_, target_.begin());
    for (int round = 0; round < 4; ++round) {  // MAX_ROUNDS
      for (int i = 0; i < m_; ++i)
        if (crossed_[i]) {
          K_[i] = 1;
          target_[i] = bound[i];
        }
      detail_.clear();
      status = eq14(A, z0, K_.data(), target_.data(), du);
      if (!crossed(A, z0, du, K_, bound)) return status;
    }
    double excess = 0.0;
    for (int i = 0; i < m_; ++i)
      if (!K_[i]) excess = std::max(excess, row_dot(A, i, du.data()) + z0[i] - bound[i]);
    if (excess > 0.0) {
      violation = std::max(violation, excess);
      if (status == CORRECTED) {
        detail_ = "rows still pushed past their bound (by up to " + g3(excess) +
                  ") after 4 rounds of the active-set loop";
        status = OVERCONSTRAINED;
      }
    }
    return status;
  }

  int solve_correct(const double* A, const double* z0, const unsigned char* K0, const double* target,
                    const double* bound, Eigen::VectorXd& du) {
    const int status = eq14(A, z0, K0, target, du);
    return correct(A, z0, K0, target, bound, du, status);
  }

  // outside the set: every row at once if (14) can, else strict priority (AnalyticBackend docstring)
  int recover(const Problem& p, double* u) {
    LawOut& law = *p.law;
    const double* bound = p.kernel->fill_bound(law);
    int status = solve_correct(p.A, p.z_nom, law.active, law.z, bound, du_);
    bool breaks = false;
    for (int i = 0; i < m_ && status != CORRECTED; ++i) {
      const double z = row_dot(p.A, i, du_.data()) + p.z_nom[i];
      breaks = breaks || (!law.violated[i] && z > bound[i] + 1e-9 * (1.0 + std::abs(bound[i])));
    }
    if (status == CORRECTED || !breaks) {
      for (int j = 0; j < nu_; ++j) u[j] += du_[j];
      return status;
    }
    eq14(p.A, p.z_nom, law.violated, law.z, du_v_);
    for (int i = 0; i < m_; ++i) {
      z_rec_[i] = row_dot(p.A, i, du_v_.data()) + p.z_nom[i];
      held_[i] = !law.violated[i] && law.active[i];
      bound_[i] = law.violated[i] ? kInf : bound[i];
    }
    detail_.clear();
    status = solve_correct(p.A, z_rec_.data(), held_.data(), law.z, bound_.data(), du_h_);
    for (int j = 0; j < nu_; ++j) u[j] += du_v_[j] + du_h_[j];
    const std::string note =
        "strict priority: the violated rows' correction (14) first, then the held rows met from that "
        "command (violation: the held rows')";
    detail_ = status == CORRECTED ? note : note + "; " + detail_;
    return status;
  }

 public:
  // Python's format(x, ".3g")
  static std::string g3(double x) {
    if (std::isnan(x)) return "nan";
    if (std::isinf(x)) return x > 0 ? "inf" : "-inf";
    char buf[40];
    std::snprintf(buf, sizeof buf, "%.3g", x);
    return buf;
  }

 private:
  int m_, nu_;
  double rcond_;
  int row_ = -1;
  Eigen::VectorXd du_, du_v_, du_h_, zc_;
  std::vector<double> target_, bound_, z_rec_;
  std::vector<unsigned char> K_, held_, crossed_;
  RowMatrix AK_;
  Eigen::VectorXd r_;
  Eigen::MatrixXd M_;
  Eigen::VectorXd y_;
  Eigen::JacobiSVD<RowMatrix> svd_;
  RowMatrix pad_;
  Eigen::VectorXd rpad_;
  std::vector<int> idx_, kept_;
  std::vector<double> norms_;
  std::vector<int> order_;
  std::string detail_;
};

}  // namespace sfcore
