// The laws: (h, hdot, z_nom) -> (phi, active, zhat, z_law, binding, violated) per row, and the bound on every
// row's pseudo input for the coupled-rows test (LawResult.bound). One struct per law, as the numpy laws
// (safetyfilter/laws/*.py), whose docstrings give the math; the numpy engine is the reference.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace sfcore {

constexpr double kInf = std::numeric_limits<double>::infinity();

// a[0..m) = +inf, two at a time where there is SSE2 (std::fill of a double is a scalar loop at -O2)
inline void fill_inf(double* a, int m) {
  int i = 0;
#if defined(__SSE2__)
  const __m128d inf = _mm_set1_pd(std::numeric_limits<double>::infinity());
  for (; i + 2 <= m; i += 2) _mm_storeu_pd(a + i, inf);
#endif
  for (; i < m; ++i) a[i] = std::numeric_limits<double>::infinity();
}

// f(i) for every i < m with flags[i] != 0, in increasing order; eight flags at a time (most rows of a large set
// are inactive: a word of zeros is skipped at once)
template <class F>
inline void for_each_flagged(const unsigned char* flags, int m, F&& f) {
  int i = 0;
  for (; i + 8 <= m; i += 8) {
    std::uint64_t w;
    std::memcpy(&w, flags + i, 8);
    if (w == 0) continue;
    for (int j = i; j < i + 8; ++j)
      if (flags[j]) f(j);
  }
  for (; i < m; ++i)
    if (flags[i]) f(i);
}

// The per-row outputs, written into the filter's result block (views owned by Python).
struct LawOut {
  double* phi;
  double* zhat;
  double* z;
  unsigned char* active;
  unsigned char* binding;
  unsigned char* violated;
  double* bound;
  bool any_binding = false;
  bool any_violated = false;
};

enum class LawKind { Conventional, Reduced, ReducedPaper, Discrete, CBF };

struct LawParams {
  LawKind kind = LawKind::Conventional;
  double dt = 0.0;  // 0: none (the conventional law on a system without dt)
  bool recovery = true;              // conventional
  int n = 10;                        // reduction
  double g = 0.5, gamma_min = -200;  // reduction, discrete
  double k0 = 0, k1 = 0, alpha = 0, p1 = 1;  // CBF: zhat = c_h h + c_v hdot, phi = h + max(hdot,0)/p1
};

class Law {
 public:
  // tol: each row's violation tolerance (Constraint.violation_tol): h above it is outside the set
  Law(const LawParams& p, std::vector<double> gamma, std::vector<int> rd, std::vector<double> tol)
      : p_(p), gamma_(std::move(gamma)), tol_(std::move(tol)), rd2_(rd.size()), m_(static_cast<int>(gamma_.size())) {
    for (int i = 0; i < m_; ++i) rd2_[i] = rd[i] == 2;
    for (int i = 0; i < m_; ++i)
      if (!rd2_[i]) rd1_rows_.push_back(i);
    k_.assign(m_, 0.0);
    for (int i = 0; i < m_; ++i) k_[i] = rd2_[i] ? -0.5 / gamma_[i] : 0.0;
    c2_.assign(m_, 0.0);
    for (int i = 0; i < m_; ++i) c2_[i] = 2.0 * gamma_[i];
    full_.assign(m_, 0.0);

    act_.assign(m_, 0);
    zs_.assign(m_, 0.0);
  }

  // Evaluate into out. Returns nothing; out.any_binding / any_violated say what happened.
  void evaluate(const double* h, const double* hdot, const double* z_nom, LawOut& out) {
    h_ = h; hdot_ = hdot; z_nom_ = z_nom;
    bound_ready_ = false;
    full_valid_ = false;
    switch (p_.kind) {
      case LawKind::Conventional: conventional(out); break;
      case LawKind::Reduced: reduced(out, false); break;
      case LawKind::ReducedPaper: reduced(out, true); break;
      case LawKind::Discrete: discrete(out); break;
      case LawKind::CBF: cbf(out); break;
    }
  }

  // LawResult.fill_bound: zhat on active rows; on the others max(guard, z_nom) (the law's own step model).
  const double* fill_bound(LawOut& out) {
    if (bound_ready_) return out.bound;
    bound_ready_ = true;
    double* bound = out.bound;
    switch (p_.kind) {
      case LawKind::Discrete:
      case LawKind::CBF:
        for (int i = 0; i < m_; ++i) bound[i] = kernel_bound_at(i, out);
        return bound;
      default:
        break;
    }
    if (p_.dt <= 0.0) {
      std::copy(out.zhat, out.zhat + m_, bound);
      return bound;
    }
    for (int i = 0; i < m_; ++i) bound[i] = out.active[i] ? out.zhat[i] : guard(i);
    return bound;
  }

  // bound - z_nom on every row (the compacted QP's rows_full; the law's bound itself is left to fill_bound): the
  // values of fill_bound's bound[i] - z_nom[i], the guards two rows at a time where there is SSE2 (maxpd(0, x)
  // is std::max(x, 0.0), maxpd(zn, g) std::max(g, zn), sqrtpd rounds as sqrt: the same bits)
  void fill_rows(LawOut& out, double* rows) {
    const double* zn = z_nom_;
    if (p_.kind == LawKind::Discrete || p_.kind == LawKind::CBF) {
      const double* bound = fill_bound(out);
      for (int i = 0; i < m_; ++i) rows[i] = bound[i] - zn[i];
      return;
    }
    if (p_.dt <= 0.0) {
      for (int i = 0; i < m_; ++i) rows[i] = out.zhat[i] - zn[i];
      return;
    }
    int i = 0;
#if defined(__SSE2__)
    const double T = p_.dt, inv_dt = 1.0 / T;
    const __m128d zero = _mm_setzero_pd(), vT = _mm_set1_pd(T), vinv = _mm_set1_pd(inv_dt);
    for (; i + 2 <= m_; i += 2) {  // (every row as rd-2 and inactive here; the others below)
      const __m128d hd = _mm_loadu_pd(hdot_ + i), zi = _mm_loadu_pd(zn + i);
      const __m128d q = _mm_max_pd(zero, _mm_mul_pd(_mm_add_pd(_mm_mul_pd(hd, vT), _mm_loadu_pd(h_ + i)),
                                                    _mm_loadu_pd(c2_.data() + i)));
      const __m128d g = _mm_mul_pd(_mm_sub_pd(_mm_sqrt_pd(q), hd), vinv);
      _mm_storeu_pd(rows + i, _mm_sub_pd(_mm_max_pd(zi, g), zi));
    }
#endif
    for (; i < m_; ++i) rows[i] = guard(i) - zn[i];
    for (const int r : rd1_rows_) rows[r] = guard(r) - zn[r];
    for_each_flagged(out.active, m_, [&](int r) { rows[r] = out.zhat[r] - zn[r]; });
  }

  int size() const { return m_; }

 private:
  // the guard of an inactive row: max(z <= (sqrt(2a max(-(h + T hdot), 0)) - hdot) / T on rd-2 rows, -h / T on
  // rd-1 rows; z_nom)
  double guard(int i) const {
    const double T = p_.dt, inv_dt = 1.0 / T;
    double g;
    if (rd2_[i]) {
      double t = (hdot_[i] * T + h_[i]) * c2_[i];  // (c2 = 2 gamma)
      t = std::sqrt(std::max(t, 0.0)) - hdot_[i];
      g = t * inv_dt;
    } else {
      g = h_[i] * (-1.0 / T);
    }
    return std::max(g, z_nom_[i]);
  }

  // the discrete and CBF laws' bound of row i: max(their kernel bound, z_nom), zhat on active rows (an idle step
  // of the discrete law computed no kernel bound: it is computed here)
  double kernel_bound_at(int i, const LawOut& out) const {
    double b = full_valid_ ? full_[i] : (p_.kind == LawKind::Discrete ? discrete_row(i) : cbf_row(i));
    b = std::max(b, z_nom_[i]);
    return out.active[i] ? out.zhat[i] : b;
  }

  // phi = h + k max(hdot, 0)^2 with k = -1/(2 gamma) on rd-2 rows (the invariance function (6)); active: phi >= 0
  void phi_continuous(LawOut& out) {
    const double* h = h_;
    const double* hdot = hdot_;
    const double* k = k_.data();
    double* phi = out.phi;
    unsigned char* active = out.active;
    int i = 0;
#if defined(__SSE2__)
    // two rows at a time, the same operations (maxpd(0, hdot) is std::max(hdot, 0.0), NaN kept; a scalar max of
    // a random sign compiles to a branch that mispredicts every other row)
    const __m128d zero = _mm_setzero_pd();
    for (; i + 2 <= m_; i += 2) {
      __m128d t = _mm_max_pd(zero, _mm_loadu_pd(hdot + i));
      t = _mm_mul_pd(t, t);
      const __m128d p = _mm_add_pd(_mm_mul_pd(t, _mm_loadu_pd(k + i)), _mm_loadu_pd(h + i));
      _mm_storeu_pd(phi + i, p);
      const int ge = _mm_movemask_pd(_mm_cmpge_pd(p, zero));
      active[i] = ge & 1;
      active[i + 1] = (ge >> 1) & 1;
    }
#endif
    for (; i < m_; ++i) {
      double t = std::max(hdot[i], 0.0);
      t = t * t;
      const double p = t * k[i] + h[i];
      phi[i] = p;
      active[i] = p >= 0.0;
    }
  }

  // the active rows' indices (act_, na_); any?
  bool collect_active(const LawOut& out) {
    int n = 0;
    int* act = act_.data();
    for_each_flagged(out.active, m_, [&](int i) { act[n++] = i; });
    na_ = n;
    return n > 0;
  }

  void flag_violated(LawOut& out) {
    const double* h = h_;
    const double* tol = tol_.data();
    unsigned char* violated = out.violated;
    unsigned char any = 0;
    int i = 0;
#if defined(__SSE2__)
    for (; i + 2 <= m_; i += 2) {
      const int v = _mm_movemask_pd(_mm_cmpgt_pd(_mm_loadu_pd(h + i), _mm_loadu_pd(tol + i)));
      violated[i] = v & 1;
      violated[i + 1] = (v >> 1) & 1;
      any |= v;
    }
#endif
    for (; i < m_; ++i) {
      const unsigned char v = h[i] > tol[i];
      violated[i] = v;
      any |= v;
    }
    out.any_violated = any != 0;
  }

  double h_max() const {
    double h_max = -kInf;
    for (int i = 0; i < m_; ++i) h_max = std::max(h_max, h_[i]);
    return h_max;
  }

  void idle(LawOut& out) {
    for (int i = 0; i < m_; ++i) {
      out.zhat[i] = kInf;
      out.binding[i] = 0;
      out.violated[i] = 0;
      out.z[i] = z_nom_[i];
    }
    out.any_binding = out.any_violated = false;
  }

  void finish(LawOut& out) {
    bool any = false;
    for (int i = 0; i < m_; ++i) {
      if (!out.active[i]) out.zhat[i] = kInf;
      out.z[i] = std::min(z_nom_[i], out.zhat[i]);
      out.binding[i] = out.zhat[i] < z_nom_[i];
      any = any || out.binding[i];
    }
    out.any_binding = any;
  }

  // finish with zhat known on the active rows only (zs_[k] of row act_[k]): the others get zhat = inf, so
  // z = min(z_nom, inf) = z_nom and binding = (inf < z_nom) = false, written at once
  void finish_active(LawOut& out) {
    fill_inf(out.zhat, m_);
    std::copy(z_nom_, z_nom_ + m_, out.z);
    std::fill(out.binding, out.binding + m_, 0);
    bool any = false;
    for (int k = 0; k < na_; ++k) {
      const int i = act_[k];
      const double zh = zs_[k];
      out.zhat[i] = zh;
      out.z[i] = std::min(z_nom_[i], zh);
      out.binding[i] = zh < z_nom_[i];
      any = any || out.binding[i];
    }
    out.any_binding = any;
  }

  // (13) as an upper bound, with the recovery rule of InvarianceLaw
  void conventional(LawOut& out) {
    phi_continuous(out);
    if (!collect_active(out)) return idle(out);
    flag_violated(out);
    const bool recover = p_.recovery && h_max() > 0.0;
    const double T = p_.dt;
    for (int k = 0; k < na_; ++k) {  // (the others' zhat is inf: finish_active)
      const int i = act_[k];
      zs_[k] = gamma_[i];
      bool away;
      if (recover) {
        const double hp = std::max(h_[i], 0.0);
        const double depth = T > 0.0 ? 100.0 * T * T * -gamma_[i] : 0.0;  // RECOVERY_STEPS T^2 |gamma|
        const double thr = h_[i] <= depth ? hp * (1.0 / 2.0) : std::sqrt(hp * (-2.0 * gamma_[i]));
        away = hdot_[i] < -thr;
      } else {
        away = hdot_[i] < 0.0;
      }
      if (away && rd2_[i]) zs_[k] = 0.0;
    }
    finish_active(out);
  }

  // the chattering reduction (19)-(24), corrected or as printed
  void reduced(LawOut& out, bool paper) {
    const double T = p_.dt, n = p_.n, g = p_.g;
    phi_continuous(out);
    for (const int i : rd1_rows_) {
      const double t = std::max(z_nom_[i] * T + h_[i], h_[i]);
      out.active[i] = t >= 0.0;
    }
    if (!collect_active(out)) return idle(out);
    flag_violated(out);
    const double a_h = -(1 - g) / ((n - 1) * T * T);
    const double a_v = -g / (n * T) - (1 - g) * n / ((n - 1) * T);
    const double inv_T2 = 1.0 / (T * T), minus_inv_T = -1.0 / T;
    if (paper) return reduced_paper(out, a_h, a_v, inv_T2, minus_inv_T);
    for (int k = 0; k < na_; ++k) {  // (the others' zhat is inf: finish_active)
      const int i = act_[k];
      // the discriminant of (19) with max(hdot, 0)^2 (phi's t, again), its smaller-magnitude root
      double t = std::max(hdot_[i], 0.0);
      t = t * t;
      const double disc = t * (-T * T) + h_[i] * h_[i];
      const bool rooted = h_[i] <= 0.0 && disc >= 0.0;
      double zh = (std::sqrt(std::max(disc, 0.0)) + h_[i]) * inv_T2;
      if (!rooted) zh = h_[i] * a_h + hdot_[i] * a_v;  // (22)
      if (!rd2_[i]) zh = h_[i] * minus_inv_T;
      zs_[k] = std::max(zh, p_.gamma_min);
    }
    finish_active(out);
  }

  void reduced_paper(LawOut& out, double a_h, double a_v, double inv_T2, double minus_inv_T) {
    const double T = p_.dt;
    bool any = false;
    for (int i = 0; i < m_; ++i) {
      const double disc = hdot_[i] * hdot_[i] * (-4.0 * T * T) + h_[i] * h_[i];
      const double root = (std::sqrt(std::max(disc, 0.0)) + h_[i]) * inv_T2;
      double zh = h_[i] * a_h + hdot_[i] * a_v;  // (22) everywhere
      const bool case12 = hdot_[i] > 0.0 && out.phi[i] > 0.0;
      const bool case1 = case12 && h_[i] <= 0.0 && disc >= 0.0;
      const bool case2 = case12 && h_[i] > 0.0;
      if (case1) zh = root;
      zh = std::max(zh, p_.gamma_min);
      bool m2 = case1 || case2;
      const bool case3 = hdot_[i] < 0.0 && z_nom_[i] > 0.0 && !m2;
      if (case3) zh = 0.0;
      m2 = (m2 || case3) && rd2_[i] && out.active[i];
      if (!rd2_[i]) {
        zh = std::max(h_[i] * minus_inv_T, p_.gamma_min);
        m2 = m2 || out.active[i];
      }
      if (!m2) zh = kInf;
      out.zhat[i] = zh;
      double z = z_nom_[i];
      if (m2 && rd2_[i]) z = zh;
      if (!rd2_[i]) z = std::min(z, zh);
      out.z[i] = z;
      out.binding[i] = z != z_nom_[i];
      any = any || out.binding[i];
    }
    out.any_binding = any;
  }

  // D^-1 on its linear pieces, zhat = max((D^-1(d) - hdot) / T, gamma_min); rd-1: -h / T
  void discrete_bound(double* zhat) const {
    for (int i = 0; i < m_; ++i) zhat[i] = discrete_row(i);
  }
  double discrete_row(int i) const {
    const double T = p_.dt;
    if (!rd2_[i]) return std::max(h_[i] * (-1.0 / T), p_.gamma_min);
    const double a = std::abs(gamma_[i]);
    const double d = hdot_[i] * -T - h_[i];
    double t = std::max(d, 0.0) * (8.0 / (T * T * a)) + 1.0;
    t = std::ceil((std::sqrt(t) - 1.0) * 0.5);
    t = std::max(t, 1.0);  // the piece m holding d
    double mv = (t - 1.0) * t * (0.5 * T * T * a) + d;
    mv /= t * T;  // D^-1(d)
    return std::max((mv - hdot_[i]) * (1.0 / T), p_.gamma_min);
  }

  void discrete(LawOut& out) {
    const double T = p_.dt;
    bool may_bind = false;
    for (int i = 0; i < m_; ++i) {
      const double a = std::abs(gamma_[i]);
      // phi = h + D(hdot)
      const double v = std::max(hdot_[i], 0.0);
      double mm = std::ceil(v * (1.0 / (T * a)));
      double phi = mm * v - mm * (mm - 1.0) * (0.5 * T * a);
      phi *= T;
      out.phi[i] = rd2_[i] ? phi + h_[i] : h_[i];
      const double d = hdot_[i] * -T - h_[i];
      // a cheap sufficient test for "inactive": D(v) <= T v + v^2 / (2a)
      double test;
      if (rd2_[i]) {
        const double vp = std::max(z_nom_[i] * T + hdot_[i], 0.0);
        test = std::max((vp * (0.5 / a) + T) * vp - d, h_[i]);
      } else {
        test = std::max(z_nom_[i] * T + h_[i], h_[i]);
      }
      may_bind = may_bind || test >= 0.0;
    }
    if (!may_bind) {
      std::fill(out.active, out.active + m_, 0);
      return idle(out);
    }
    discrete_bound(out.zhat);
    std::copy(out.zhat, out.zhat + m_, full_.begin());
    full_valid_ = true;
    for (int i = 0; i < m_; ++i) out.active[i] = out.zhat[i] <= z_nom_[i] || h_[i] >= 0.0;
    if (!collect_active(out)) return idle(out);
    flag_violated(out);
    finish(out);
  }

  void cbf_bound(double* full) const {
    for (int i = 0; i < m_; ++i) full[i] = cbf_row(i);
  }
  double cbf_row(int i) const {
    return rd2_[i] ? h_[i] * -p_.k0 + hdot_[i] * -p_.k1 : h_[i] * -p_.alpha + hdot_[i] * 0.0;
  }

  void cbf(LawOut& out) {
    cbf_bound(full_.data());
    full_valid_ = true;
    for (int i = 0; i < m_; ++i) {
      const double inv_p1 = rd2_[i] ? 1.0 / p_.p1 : 0.0;
      out.phi[i] = h_[i] + std::max(hdot_[i], 0.0) * inv_p1;
      out.active[i] = full_[i] <= z_nom_[i] || h_[i] >= 0.0;
    }
    if (!collect_active(out)) return idle(out);
    flag_violated(out);
    std::copy(full_.begin(), full_.end(), out.zhat);
    finish(out);
  }

  LawParams p_;
  std::vector<double> gamma_, tol_;
  std::vector<char> rd2_;
  int m_;
  std::vector<int> rd1_rows_;  // the rd-1 rows (the reduction's activity test differs on them)
  std::vector<double> k_;      // phi's factor: -1 / (2 gamma) on rd-2 rows, 0 on rd-1 rows
  std::vector<double> c2_;     // 2 gamma
  std::vector<double> full_;
  std::vector<int> act_;       // the active rows of this step (na_ of them), in order
  std::vector<double> zs_;     // their zhat (finish_active)
  int na_ = 0;
  bool full_valid_ = false, bound_ready_ = false;
  const double *h_ = nullptr, *hdot_ = nullptr, *z_nom_ = nullptr;
};

}  // namespace sfcore
