// The discrete law's exact prediction on the Cartesian system (safetyfilter/prediction.py documents it; the
// numpy engine is the reference): the rows that explicit Euler does not move as a double integrator (spheres,
// the cone) get their sampled rate (h1 - h) / T and their sampled pseudo input (h2(u) - 2 h1 + h) / T^2,
// linearized at a command and iterated (Newton) by the filter. The poses one and two steps ahead come from the
// integrator's own arithmetic (CartesianSystem.step, systems.cartesian.advance_pose), bit for bit.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <variant>
#include <vector>

#include "kinematics.hpp"
#include "rows.hpp"

namespace sfcore {

// advance_pose: p+ = p + T v, q+ = exp(T w / 2) * q (world-frame w), renormalized
inline void advance_pose(const double p[3], const double q[4], const double twist[6], double T, double p_out[3],
                         double q_out[4]) {
  const double qw = q[0], qx = q[1], qy = q[2], qz = q[3];
  const double rx = T * twist[3], ry = T * twist[4], rz = T * twist[5];
  const double angle = std::sqrt(rx * rx + ry * ry + rz * rz);
  const double k = angle > 1e-4 ? std::sin(0.5 * angle) / angle : 0.5 - angle * angle / 48.0;
  const double ew = std::cos(0.5 * angle), ex = k * rx, ey = k * ry, ez = k * rz;
  const double nw = ew * qw - ex * qx - ey * qy - ez * qz;
  const double nx = ew * qx + ex * qw + ey * qz - ez * qy;
  const double ny = ew * qy - ex * qz + ey * qw + ez * qx;
  const double nz = ew * qz + ex * qy - ey * qx + ez * qw;
  const double inv = 1.0 / std::sqrt(nw * nw + nx * nx + ny * ny + nz * nz);
  p_out[0] = p[0] + T * twist[0];
  p_out[1] = p[1] + T * twist[1];
  p_out[2] = p[2] + T * twist[2];
  q_out[0] = nw * inv; q_out[1] = nx * inv; q_out[2] = ny * inv; q_out[3] = nz * inv;
}

// The left Jacobian of SO(3) at the rotation vector phi (row-major 3 x 3), as systems.cartesian._left_jacobian
inline void left_jacobian(const double phi[3], double J[9]) {
  const double x = phi[0], y = phi[1], z = phi[2];
  const double t2 = x * x + y * y + z * z;
  double a, c;
  if (t2 > 1e-8) {
    const double t = std::sqrt(t2);
    a = (1.0 - std::cos(t)) / t2;
    c = (t - std::sin(t)) / (t2 * t);
  } else {
    a = 0.5 - t2 / 24.0;
    c = 1.0 / 6.0 - t2 / 120.0;
  }
  J[0] = 1.0 + c * (x * x - t2); J[1] = -a * z + c * x * y;     J[2] = a * y + c * x * z;
  J[3] = a * z + c * x * y;      J[4] = 1.0 + c * (y * y - t2); J[5] = -a * x + c * y * z;
  J[6] = -a * y + c * x * z;     J[7] = a * x + c * y * z;      J[8] = 1.0 + c * (z * z - t2);
}

template <class Block>
class CartesianPrediction {
 public:
  // rows: the predicted rows (relative degree 2 of the predicted blocks); blocks: their block indices, starts
  // their first rows; A_e, b_e, hdot_e: the enforced rows (the Python filter's Prediction arrays)
  CartesianPrediction(int m, int nu, double T, std::vector<int> rows, std::vector<int> blocks, std::vector<int> starts,
                      double* A_e, double* b_e, double* hdot_e)
      : m_(m), nu_(nu), T_(T), rows_(std::move(rows)), blocks_(std::move(blocks)), starts_(std::move(starts)),
        A_e_(A_e), b_e_(b_e), hdot_e_(hdot_e), h1_(m), hd1_(m), c1_(m), G1_(6 * m), h2_(m), hd2_(m), c2_(m),
        G2_(6 * m), h0_(m), u_at_(nu) {}

  // the constant parts of the predicted blocks' G (linear rows of moving geometry write only h, hdot, c)
  void prepare(const std::vector<Block>& blocks) {
    for (double* G : {G1_.data(), G2_.data()}) {
      for (std::size_t k = 0; k < blocks_.size(); ++k) {
        const int s = starts_[k];
        double* c = G == G1_.data() ? c1_.data() : c2_.data();
        RowView view{h0_.data() + s, h0_.data() + s, G + 6 * static_cast<std::ptrdiff_t>(s), c + s, 6};
        std::visit([&](auto& blk) { blk.prepare(view); }, blocks[blocks_[k]]);
      }
    }
  }

  bool empty() const { return rows_.empty(); }
  const std::vector<int>& rows() const { return rows_; }

  // no prediction this step: the enforced rows are the rows
  void plain(const double* A, const double* b, const double* hdot) const {
    std::copy(A, A + static_cast<std::ptrdiff_t>(m_) * nu_, A_e_);
    std::copy(b, b + m_, b_e_);
    std::copy(hdot, hdot + m_, hdot_e_);
  }

  // h1 at the pose after this step, the sampled rates, and the model linearized at u_lin
  void start(const std::vector<Block>& blocks, const double* p, const double* q, const double* twist,
             const double* A, const double* b, const double* h, const double* hdot, const double* u_lin) {
    plain(A, b, hdot);
    advance_pose(p, q, twist, T_, p1_, q1_);
    for (int k = 0; k < 6; ++k) state_twist_[k] = twist[k];
    Frame f1;
    f1.p = p1_; f1.q = q1_; f1.twist = zero_; f1.ahead = T_;  // moving geometry where it is then
    evaluate(blocks, f1, h1_.data(), hd1_.data(), G1_.data(), c1_.data());
    for (int i : rows_) {
      h0_[i] = h[i];
      hdot_e_[i] = (h1_[i] - h0_[i]) / T_;
    }
    evaluate_at(blocks, u_lin);
    install();
  }

  // the rows two steps ahead under this step's input u: h2(u) and the enforced gradient there (G2 [I 0; 0 J_l])
  void evaluate_at(const std::vector<Block>& blocks, const double* u) {
    for (int j = 0; j < nu_; ++j) u_at_[j] = u[j];
    const double T = T_;
    double tw[6];
    for (int k = 0; k < 3; ++k) tw[k] = state_twist_[k] + T * u[k];
    for (int k = 3; k < 6; ++k) tw[k] = state_twist_[k] + T * u[k];
    advance_pose(p1_, q1_, tw, T, p2_, q2_);
    const double phi[3] = {T * tw[3], T * tw[4], T * tw[5]};
    left_jacobian(phi, Jl_);
    Frame f2;
    f2.p = p2_; f2.q = q2_; f2.twist = zero_; f2.ahead = 2.0 * T;
    evaluate(blocks, f2, h2_.data(), hd2_.data(), G2_.data(), c2_.data());
  }

  // the linear model at the last evaluate_at point into the enforced rows
  void install() {
    for (int i : rows_) {
      const double* g = &G2_[6 * static_cast<std::size_t>(i)];
      double* a = A_e_ + static_cast<std::ptrdiff_t>(i) * nu_;
      a[0] = g[0]; a[1] = g[1]; a[2] = g[2];
      for (int c = 0; c < 3; ++c) a[3 + c] = g[3] * Jl_[c] + g[4] * Jl_[3 + c] + g[5] * Jl_[6 + c];
      double au = 0.0;
      for (int j = 0; j < nu_; ++j) au += a[j] * u_at_[j];
      b_e_[i] = sampled(i) - au;  // (the sampled second difference holds the geometry's motion too)
    }
  }

  // how far the true h2(u) exceeds the installed model (m or rad), at most; flags the rows above tol
  double residual(double tol, unsigned char* missed) const {
    double worst = -kInf;
    for (int i = 0; i < m_; ++i) missed[i] = 0;
    for (int i : rows_) {
      const double* a = A_e_ + static_cast<std::ptrdiff_t>(i) * nu_;
      double model = 0.0;
      for (int j = 0; j < nu_; ++j) model += a[j] * u_at_[j];
      model += b_e_[i];
      const double r = (sampled(i) - model) * (T_ * T_);
      worst = std::max(worst, r);
      missed[i] = r > tol;
    }
    return worst;
  }

 private:
  double sampled(int i) const { return (h2_[i] - 2.0 * h1_[i] + h0_[i]) / (T_ * T_); }

  void evaluate(const std::vector<Block>& blocks, const Frame& f, double* h, double* hdot, double* G, double* c) {
    for (std::size_t k = 0; k < blocks_.size(); ++k) {
      const int s = starts_[k];
      RowView view{h + s, hdot + s, G + 6 * static_cast<std::ptrdiff_t>(s), c + s, 6};
      std::visit([&](auto& blk) { blk.evaluate(f, view); }, blocks[blocks_[k]]);
    }
  }

  int m_, nu_;
  double T_;
  std::vector<int> rows_, blocks_, starts_;
  double *A_e_, *b_e_, *hdot_e_;
  std::vector<double> h1_, hd1_, c1_, G1_, h2_, hd2_, c2_, G2_, h0_, u_at_;
  double p1_[3] = {0, 0, 0}, q1_[4] = {1, 0, 0, 0}, p2_[3] = {0, 0, 0}, q2_[4] = {1, 0, 0, 0};
  double state_twist_[6] = {0, 0, 0, 0, 0, 0}, zero_[6] = {0, 0, 0, 0, 0, 0}, Jl_[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
};

}  // namespace sfcore

namespace sfcore {

// The same prediction on a manipulator whose kinematics the core computes (systems/manipulator.py:
// ManipulatorPredictor and prediction.py are the reference): q1 = integrate(q, T v), q2 = integrate(q1,
// T (v + T u)) through Pinocchio on the kinematics' own prediction Data; the task rows are evaluated at the
// frame's predicted poses (zero twist) and mapped by the frame Jacobian at q2 (A_s = G2 J(q2)), the body rows
// (joint rows, exact_prediction) at the predicted body points (A_s = dh/dq at q2: d q2 / d u = T^2 I).
template <class Block>
class ManipulatorPrediction {
 public:
  // task: per predicted block, whether its rows are task rows (G, c of stride 6) or joint rows (A, b)
  ManipulatorPrediction(int m, int nu, double T, std::vector<int> rows, std::vector<int> blocks,
                        std::vector<int> starts, std::vector<unsigned char> task, Kinematics* kin, double* A_e,
                        double* b_e, double* hdot_e)
      : m_(m), nu_(nu), T_(T), rows_(std::move(rows)), blocks_(std::move(blocks)), starts_(std::move(starts)),
        task_(std::move(task)), kin_(kin), A_e_(A_e), b_e_(b_e), hdot_e_(hdot_e), h1_(m), hd1_(m), c1_(m),
        G1_(6 * m), A1_(static_cast<std::size_t>(m) * nu), h2_(m), hd2_(m), c2_(m), G2_(6 * m),
        A2_(static_cast<std::size_t>(m) * nu), h0_(m), u_at_(nu) {}

  void prepare(const std::vector<Block>& blocks) {
    for (int set = 0; set < 2; ++set)
      for (std::size_t k = 0; k < blocks_.size(); ++k) {
        RowView view = view_of(k, h0_.data(), h0_.data(), set == 0 ? G1_.data() : G2_.data(),
                               set == 0 ? A1_.data() : A2_.data(), set == 0 ? c1_.data() : c2_.data());
        std::visit([&](auto& blk) { blk.prepare(view); }, blocks[blocks_[k]]);
      }
  }

  void plain(const double* A, const double* b, const double* hdot) const {
    std::copy(A, A + static_cast<std::ptrdiff_t>(m_) * nu_, A_e_);
    std::copy(b, b + m_, b_e_);
    std::copy(hdot, hdot + m_, hdot_e_);
  }

  // h1 at q1, the sampled rates, and the model linearized at u_lin
  void start(const std::vector<Block>& blocks, const double* qpos, const double* qvel, const double* A,
             const double* b, const double* h, const double* hdot, const double* u_lin) {
    plain(A, b, hdot);
    kin_->predict_next(qpos, qvel, T_);
    Frame f1;
    f1.p = kin_->pred_position(); f1.R = kin_->pred_rotation(); f1.twist = zero_;
    f1.qpos = kin_->pred_q(); f1.qvel = kin_->pred_v(); f1.ahead = T_; f1.bodies = &kin_->pred_bodies();
    evaluate(blocks, f1, h1_.data(), hd1_.data(), G1_.data(), A1_.data(), c1_.data());
    for (int i : rows_) {
      h0_[i] = h[i];
      hdot_e_[i] = (h1_[i] - h0_[i]) / T_;
    }
    evaluate_at(blocks, u_lin);
    install();
  }

  // h2(u) at q2 and the enforced gradient there (task rows: G2 J(q2))
  void evaluate_at(const std::vector<Block>& blocks, const double* u) {
    for (int j = 0; j < nu_; ++j) u_at_[j] = u[j];
    kin_->predict_after(u_at_.data());
    Frame f2;
    f2.p = kin_->pred_position(); f2.R = kin_->pred_rotation(); f2.twist = zero_;
    f2.qpos = kin_->pred_q(); f2.qvel = kin_->pred_v(); f2.ahead = 2.0 * T_; f2.bodies = &kin_->pred_bodies();
    evaluate(blocks, f2, h2_.data(), hd2_.data(), G2_.data(), A2_.data(), c2_.data());
    const double* J = kin_->pred_jacobian();
    for (std::size_t k = 0; k < blocks_.size(); ++k) {
      if (!task_[k]) continue;
      const int s = starts_[k], n = sizes_[k];
      for (int i = s; i < s + n; ++i) {
        const double* g = &G2_[6 * static_cast<std::size_t>(i)];
        double* a = &A2_[static_cast<std::size_t>(i) * nu_];
        for (int j = 0; j < nu_; ++j) {
          double acc = 0.0;
          for (int r = 0; r < 6; ++r) acc += g[r] * J[r * nu_ + j];
          a[j] = acc;
        }
      }
    }
  }

  void install() {
    for (int i : rows_) {
      const double* a2 = &A2_[static_cast<std::size_t>(i) * nu_];
      double* a = A_e_ + static_cast<std::ptrdiff_t>(i) * nu_;
      double au = 0.0;
      for (int j = 0; j < nu_; ++j) {
        a[j] = a2[j];
        au += a2[j] * u_at_[j];
      }
      b_e_[i] = sampled(i) - au;
    }
  }

  double residual(double tol, unsigned char* missed) const {
    double worst = -std::numeric_limits<double>::infinity();
    for (int i = 0; i < m_; ++i) missed[i] = 0;
    for (int i : rows_) {
      const double* a = A_e_ + static_cast<std::ptrdiff_t>(i) * nu_;
      double model = 0.0;
      for (int j = 0; j < nu_; ++j) model += a[j] * u_at_[j];
      model += b_e_[i];
      const double r = (sampled(i) - model) * (T_ * T_);
      worst = std::max(worst, r);
      missed[i] = r > tol;
    }
    return worst;
  }

  void set_sizes(std::vector<int> sizes) { sizes_ = std::move(sizes); }

 private:
  double sampled(int i) const { return (h2_[i] - 2.0 * h1_[i] + h0_[i]) / (T_ * T_); }

  RowView view_of(std::size_t k, double* h, double* hdot, double* G, double* A, double* c) const {
    const std::ptrdiff_t s = starts_[k];
    if (task_[k]) return RowView{h + s, hdot + s, G + 6 * s, c + s, 6};
    return RowView{h + s, hdot + s, A + s * nu_, c + s, nu_};  // (joint rows: A and b directly; b into c)
  }

  void evaluate(const std::vector<Block>& blocks, const Frame& f, double* h, double* hdot, double* G, double* A,
                double* c) {
    for (std::size_t k = 0; k < blocks_.size(); ++k) {
      RowView view = view_of(k, h, hdot, G, A, c);
      std::visit([&](auto& blk) { blk.evaluate(f, view); }, blocks[blocks_[k]]);
    }
  }

  int m_, nu_;
  double T_;
  std::vector<int> rows_, blocks_, starts_, sizes_;
  std::vector<unsigned char> task_;
  Kinematics* kin_;
  double *A_e_, *b_e_, *hdot_e_;
  std::vector<double> h1_, hd1_, c1_, G1_, A1_, h2_, hd2_, c2_, G2_, A2_, h0_, u_at_;
  double zero_[6] = {0, 0, 0, 0, 0, 0};
};

}  // namespace sfcore
