// One filter step, fused: rows -> z_nom -> law -> backend -> the filter's checks of the command
// (safetyfilter/filter.py: SafetyFilter.step is the reference and documents every rule). The arrays are the
// Python filter's own workspace (its FilterResult block, rows A and b, the law's violated flags and bound),
// so the numpy helpers that compose a detail read what this step wrote. Nothing is allocated per step.
#pragma once

#include <chrono>
#include <cmath>
#include <limits>
#include <string>
#include <variant>
#include <vector>

#include <memory>

#include "analytic.hpp"
#include "body.hpp"
#include "kinematics.hpp"
#include "laws.hpp"
#include "prediction.hpp"
#include "qp.hpp"
#include "rows.hpp"

namespace sfcore {

using Block = std::variant<LinearRows, SphereRows, ConeRows, JointRows, ArmRows, SelfRows>;

// Where the step reads and writes (pointers into arrays the Python filter owns and keeps alive).
struct Workspace {
  double *u_nom, *u, *h, *hdot, *phi, *z_nom, *zhat, *z_law, *slack;
  unsigned char *active, *binding, *violated;
  double *A, *b, *bound;
  double *G, *c;  // the task rows' frame-space gradient and curvature (== A, b when the Jacobian is the identity)
  int task_rows;  // the first task_rows rows are task rows (then joint rows, which write A and b directly)
  bool identity_jacobian;
};

// What the Python side reads after a step that is not plainly ok/corrected.
constexpr int NEEDS_BACKEND = 7;  // the step goes on in Python: the backend, then the filter's checks
constexpr int NEEDS_NUMPY = 8;    // the step is the numpy engine's (the discrete law's exact prediction)
constexpr int NEEDS_SOLVE = 9;    // the QP is built (qp.hpp): Python solves it and hands the solution to qp_result
constexpr int NEEDS_RESUME = 10;  // the QP's solution is not plainly met: Python's _BoundQP resumes from here

// The window test of the discrete law's prediction (prediction.Prediction.near): the rows that explicit Euler
// does not move as a double integrator, and when one of them may be near its kernel's boundary.
struct PredictionWindow {
  std::vector<int> rows;      // the predicted rows
  std::vector<double> a;      // their |gamma|
  double T = 0.0, factor = 4.0;  // prediction.WINDOW
  bool near(const double* h, const double* hdot, const double* z_nom, const double* b) const {
    for (std::size_t k = 0; k < rows.size(); ++k) {
      const int i = rows[k];
      const double ak = a[k];
      double vp = hdot[i] + T * z_nom[i];
      vp = vp > 0.0 ? vp : 0.0;
      const double upper = h[i] + T * hdot[i] + T * vp + vp * vp * (0.5 / ak);
      const double w = factor * T * T * (std::abs(z_nom[i]) + std::abs(b[i]) + ak) *
                       (2.0 + (std::abs(hdot[i]) + T * std::abs(z_nom[i])) * (1.0 / (ak * T)));
      if ((upper > h[i] ? upper : h[i]) + w >= 0.0) return true;
    }
    return false;
  }
};

enum Note : int {
  NOTE_NONE = 0,
  NOTE_NONUNIT = 1,      // the quaternion is not unit: Python raises the documented StateError
  NOTE_NONFINITE = 2,    // rows or z_nom not finite: Python raises the documented StateError
  NOTE_INACCURATE = 3,   // the measured miss exceeds the check tolerance: the detail names the rows missed
  NOTE_FALLBACK = 4,     // the backend's command was not finite: the last resort is in u
  NOTE_NONFINITE_STATE = 5,  // the joint state has NaN or inf: Python raises the system's StateError
};

class Filter {
 public:
  // external: the backend runs outside the core (a QP through its solver's API); u_lo/u_hi its input bounds
  Filter(int m, int nu, std::vector<Block> blocks, const LawParams& law, std::vector<double> gamma,
         std::vector<int> rd, std::vector<double> tol, double rcond, double dt, double check_tol, const Workspace& ws,
         bool external, std::vector<double> u_lo, std::vector<double> u_hi)
      : m_(m), nu_(nu), blocks_(std::move(blocks)), law_(law, std::move(gamma), std::move(rd), std::move(tol)),
        backend_(m, nu, rcond), dt_(dt), check_tol_(check_tol), ws_(ws), external_(external),
        u_lo_(std::move(u_lo)), u_hi_(std::move(u_hi)) {
    lawout_ = LawOut{ws.phi, ws.zhat, ws.z_law, ws.active, ws.binding, ws.violated, ws.bound};
    A_e_ = ws.A; b_e_ = ws.b; hdot_e_ = ws.hdot;
    pred_missed_.assign(m, 0);
    u_prev_.assign(nu, 0.0);
    int start = 0;
    for (auto& blk : blocks_) {
      const int k = std::visit([](auto& b) { return b.size(); }, blk);
      const bool task = start < ws.task_rows;
      double* G = task ? ws.G + static_cast<std::ptrdiff_t>(start) * 6 : ws.A + static_cast<std::ptrdiff_t>(start) * nu;
      double* c = task ? ws.c + start : ws.b + start;
      views_.push_back(RowView{ws.h + start, ws.hdot + start, G, c, task ? 6 : nu});
      std::visit([&](auto& b) { b.prepare(views_.back()); }, blk);
      start += k;
    }
  }

  // A step on a manipulator: the frame's pose, twist, Jacobian J (6, nu) and drift (6,) from its kinematics.
  int step_frame(const double* p, const double* R, const double* twist, const double* J, const double* drift,
                 const double* qpos, const double* qvel, const double* u_nom, std::ptrdiff_t u_stride) {
    note_ = NOTE_NONE;
    measured_ = 0.0;
    for (int j = 0; j < nu_; ++j) ws_.u_nom[j] = u_nom[j * u_stride];
    Frame frame;
    frame.p = p; frame.R = R; frame.twist = twist; frame.qpos = qpos; frame.qvel = qvel;
    return frame_rows(frame, J, drift);
  }

  // A step on a manipulator whose kinematics the core computes (set_kinematics): the joint state (q, v),
  // contiguous. A state with NaN or inf is refused (NOTE_NONFINITE_STATE: Python raises the system's error).
  int step_joint(const double* qpos, const double* qvel, const double* u_nom, std::ptrdiff_t u_stride) {
    note_ = NOTE_NONE;
    measured_ = 0.0;
    double sq = 0.0, sv = 0.0;  // NaN or inf if any entry is: Manipulator.validate_state's sums, in its order
    for (int i = 0; i < kin_->nq(); ++i) sq += qpos[i];
    for (int i = 0; i < kin_->nv(); ++i) sv += qvel[i];
    if (!std::isfinite(sq + sv)) return fail(NOTE_NONFINITE_STATE);
    for (int j = 0; j < nu_; ++j) ws_.u_nom[j] = u_nom[j * u_stride];
    kin_->compute(qpos, qvel);
    Frame frame;
    frame.p = kin_->position(); frame.R = kin_->rotation(); frame.twist = kin_->twist();
    frame.qpos = qpos; frame.qvel = qvel; frame.bodies = &kin_->bodies();
    return frame_rows(frame, kin_->jacobian(), kin_->drift());
  }

  void set_kinematics(std::unique_ptr<Kinematics> kin) { kin_ = std::move(kin); }
  Kinematics* kinematics() { return kin_.get(); }
  // the blocks, to fill in the rows that need the kinematics (the body spheres) after set_kinematics
  std::vector<Block>& blocks() { return blocks_; }

  // Returns the status (sfcore::Status); note() says what Python must add (or raise).
  int step(const double* p, const double* q, const double* twist, const double* u_nom, std::ptrdiff_t u_stride) {
    note_ = NOTE_NONE;
    measured_ = 0.0;
    for (int j = 0; j < nu_; ++j) ws_.u_nom[j] = u_nom[j * u_stride];
    const double n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    if (!(std::abs(n2 - 1.0) <= kQuatTol2)) return fail(NOTE_NONUNIT);
    Frame frame;
    frame.p = p; frame.q = q; frame.twist = twist;
    evaluate_rows(frame);
    return finish_step(frame);
  }

 private:
  // the rows on a manipulator's frame, then one product maps every task row to the input space:
  // A = G J, b = G drift + c (J row-major)
  int frame_rows(const Frame& frame, const double* J, const double* drift) {
    evaluate_rows(frame);
    for (int i = 0; i < ws_.task_rows; ++i) {
      const double* g = ws_.G + static_cast<std::ptrdiff_t>(i) * 6;
      double* a = ws_.A + static_cast<std::ptrdiff_t>(i) * nu_;
      for (int j = 0; j < nu_; ++j) {
        double s = 0.0;
        for (int k = 0; k < 6; ++k) s += g[k] * J[k * nu_ + j];
        a[j] = s;
      }
      double s = 0.0;
      for (int k = 0; k < 6; ++k) s += g[k] * drift[k];
      ws_.b[i] = s + ws_.c[i];
    }
    return finish_step(frame);
  }

  void evaluate_rows(const Frame& frame) {
    for (std::size_t k = 0; k < blocks_.size(); ++k)
      std::visit([&](auto& b) { b.evaluate(frame, views_[k]); }, blocks_[k]);
  }

  // z_nom, the law, the backend and the filter's checks (SafetyFilter.step after the rows)
  int finish_step(const Frame& frame) {
    pred_failed_ = predicting_ = false;
    nominal_z(ws_.A, ws_.b);
    bool predicted = false;
    if (!window_.rows.empty()) {  // the discrete law's exact prediction (SafetyFilter.step, prediction.py)
      predicted = window_.near(ws_.h, ws_.hdot, ws_.z_nom, ws_.b);
      if (!predicted) {
        law_.evaluate(ws_.h, ws_.hdot, ws_.z_nom, lawout_);
        predicted = any_active();
      }
      // (a manipulator whose kinematics Python computes: the numpy engine's step)
      const bool cartesian = pred_ && frame.q != nullptr;
      const bool arm = mpred_ && frame.q == nullptr && frame.bodies != nullptr && frame.qpos != nullptr;
      if (predicted && !cartesian && !arm) return to_numpy();
      if (predicted) {
        for (int j = 0; j < nu_; ++j) u_prev_[j] = ws_.u[j];  // (the numpy engine's step starts from it)
        const double* u_lin = finite_command() ? ws_.u : ws_.u_nom;
        if (cartesian)
          pred_->start(blocks_, frame.p, frame.q, frame.twist, ws_.A, ws_.b, ws_.h, ws_.hdot, u_lin);
        else
          mpred_->start(blocks_, frame.qpos, frame.qvel, ws_.A, ws_.b, ws_.h, ws_.hdot, u_lin);
        nominal_z(A_e_, b_e_);
        law_.evaluate(ws_.h, hdot_e_, ws_.z_nom, lawout_);
      } else {
        pred_plain();
      }
    } else {
      law_.evaluate(ws_.h, ws_.hdot, ws_.z_nom, lawout_);
    }
    if (!all_finite(ws_.z_nom, lawout_.phi, m_)) return fail(NOTE_NONFINITE);
    if (external_) {
      // a predicted step outside the set: the recovery QP's first stage is an LP whose optimum need not be
      // unique, so the solver's history (the core's solves before a hand-off) could pick another vertex than the
      // numpy engine's from-scratch step does: such steps are the numpy engine's, from their start
      if (predicted && lawout_.any_violated) return to_numpy();
      predicting_ = predicted;
      solves_ = 1;
      return external_step();
    }
    const Problem problem{A_e_, b_e_, ws_.z_nom, ws_.u_nom, &lawout_, &law_};
    const auto t0 = std::chrono::steady_clock::now();
    int status = backend_.solve(problem, ws_.u);
    if (predicted && status != FALLBACK) status = newton(status, problem);
    const auto t1 = std::chrono::steady_clock::now();
    solve_time_ = std::chrono::duration<double>(t1 - t0).count();
    violation_ = backend_.violation;
    if (status != OK && !finite_command()) return last_resort(status);
    if (status == OK) {
      violation_ = 0.0;  // u = u_nom, and nothing binds: every active row is met
    } else if (backend_.has_miss && !(backend_.miss > check_tol_)) {
      violation_ = std::max(violation_, backend_.miss);
    } else {
      status = measure(status);
    }
    if (pred_failed_ && (status == OK || status == CORRECTED || status == RECOVERING)) {
      if (status != INACCURATE) fallback_status_ = status;
      status = INACCURATE;  // the detail names the rows (Python: prediction_missed)
    }
    if (lawout_.any_violated && (status == OK || status == CORRECTED)) status = RECOVERING;
    if (predicted) ++predicted_steps_;
    status_ = status;
    return status;
  }

  // a step the core does not finish (the numpy engine's, from its start): the last command back in u, the
  // linearization point of the numpy engine's prediction
  int to_numpy() {
    if (predicting_)
      for (int j = 0; j < nu_; ++j) ws_.u[j] = u_prev_[j];
    predicting_ = false;
    ++numpy_steps_;
    return NEEDS_NUMPY;
  }

  // the prediction of this filter's system (the Cartesian system's or a manipulator's)
  void pred_plain() {
    if (pred_) pred_->plain(ws_.A, ws_.b, ws_.hdot);
    if (mpred_) mpred_->plain(ws_.A, ws_.b, ws_.hdot);
  }
  void pred_evaluate_at() {
    if (mpred_) mpred_->evaluate_at(blocks_, ws_.u);
    else pred_->evaluate_at(blocks_, ws_.u);
  }
  double pred_residual(double tol) {
    return mpred_ ? mpred_->residual(tol, pred_missed_.data()) : pred_->residual(tol, pred_missed_.data());
  }
  void pred_install() {
    if (mpred_) mpred_->install();
    else pred_->install();
  }

  void nominal_z(const double* A, const double* b) { rows_times(A, m_, nu_, ws_.u_nom, b, ws_.z_nom); }

  // the prediction's iteration (SafetyFilter._newton): while the true h two steps ahead exceeds the model the
  // backend met by more than PREDICTION_TOL, install the model at the command and solve again (3 solves in all)
  int newton(int status, const Problem& problem) {
    constexpr double tol = 1e-13;  // prediction.PREDICTION_TOL
    constexpr int solves_max = 3;  // prediction.NEWTON_SOLVES
    double miss = 0.0;
    for (int solves = 1; solves <= solves_max; ++solves) {
      if (!finite_command()) return status;
      pred_evaluate_at();
      miss = pred_residual(tol);
      if (!(miss > tol)) return status;
      if (solves == solves_max) break;
      pred_install();
      nominal_z(A_e_, b_e_);
      law_.evaluate(ws_.h, hdot_e_, ws_.z_nom, lawout_);
      status = backend_.solve(problem, ws_.u);
      if (status == FALLBACK) return status;
    }
    pred_failed_ = true;
    pred_miss_ = miss;
    return status;
  }

 public:
  void set_window(PredictionWindow w) { window_ = std::move(w); }
  // the exact prediction on the Cartesian system: its rows, blocks and the enforced arrays it writes
  void set_prediction(double T, std::vector<int> rows, std::vector<int> blocks, std::vector<int> starts, double* A_e,
                      double* b_e, double* hdot_e) {
    A_e_ = A_e; b_e_ = b_e; hdot_e_ = hdot_e;
    pred_ = std::make_unique<CartesianPrediction<Block>>(m_, nu_, T, std::move(rows), std::move(blocks),
                                                         std::move(starts), A_e, b_e, hdot_e);
    pred_->prepare(blocks_);
  }
  // the same on a manipulator whose kinematics the core computes (after set_kinematics); task: per block
  void set_manipulator_prediction(double T, std::vector<int> rows, std::vector<int> blocks, std::vector<int> starts,
                                  std::vector<int> sizes, std::vector<unsigned char> task, double* A_e, double* b_e,
                                  double* hdot_e) {
    A_e_ = A_e; b_e_ = b_e; hdot_e_ = hdot_e;
    mpred_ = std::make_unique<ManipulatorPrediction<Block>>(m_, nu_, T, std::move(rows), std::move(blocks),
                                                            std::move(starts), std::move(task), kin_.get(), A_e, b_e,
                                                            hdot_e);
    mpred_->set_sizes(std::move(sizes));
    mpred_->prepare(blocks_);
  }
  bool predicts() const { return pred_ || mpred_; }
  bool prediction_failed() const { return pred_failed_; }
  double prediction_miss() const { return pred_miss_; }
  std::vector<int> prediction_missed() const {
    std::vector<int> out;
    for (int i = 0; i < m_; ++i)
      if (pred_missed_[i]) out.push_back(i);
    return out;
  }
  int note() const { return note_; }
  double violation() const { return violation_; }
  double measured() const { return measured_; }
  double solve_time() const { return solve_time_; }
  bool any_violated() const { return lawout_.any_violated; }
  bool any_binding() const { return lawout_.any_binding; }
  const std::string& backend_detail() const { return backend_.detail(); }
  int status_before_fallback() const { return fallback_status_; }
  int size() const { return m_; }
  int input_dim() const { return nu_; }
  // The braking check of a recovering step's detail (braking.unreachable_rows: a row whose bound zhat_i is below
  // z_min_i = b_i + sum_j min(A_ij u_lo_j, A_ij u_hi_j) + tol (1 + |zhat_i|) is out of the input bounds' reach),
  // decided here only where it is clear: true when every row is within reach by more than the round-off of the
  // sum, so that the detail names no row and can be left pending; false when some row may be out of reach (Python
  // then computes and names them: the reference). Only for a filter with input bounds (external, u_lo/u_hi set).
  bool reach_clear() const {
    if (u_lo_.size() != static_cast<std::size_t>(nu_) || u_hi_.size() != static_cast<std::size_t>(nu_)) return false;
    constexpr double kReachTol = 1e-9;     // braking.REACH_TOLERANCE
    constexpr double kRoundOff = 1e-12;    // beyond any difference of summation order over nu terms
    for (int i = 0; i < m_; ++i) {
      const double zhat = ws_.zhat[i];
      if (zhat == std::numeric_limits<double>::infinity()) continue;  // no bound on this row
      const double* a = ws_.A + static_cast<std::ptrdiff_t>(i) * nu_;
      double zmin = ws_.b[i], size = std::abs(ws_.b[i]);
      for (int j = 0; j < nu_; ++j) {
        if (a[j] == 0.0) continue;  // (0 * inf: the row does not depend on that input)
        const double t = a[j] * (a[j] > 0.0 ? u_lo_[j] : u_hi_[j]);
        zmin += t;
        size += std::abs(t);
      }
      if (zmin == -std::numeric_limits<double>::infinity()) continue;  // unlimited braking
      const double limit = zhat + kReachTol * (1.0 + std::abs(zhat));
      if (!(zmin + kRoundOff * (1.0 + size + std::abs(zhat)) < limit)) return false;  // (NaN too: Python decides)
    }
    return true;
  }
  // the bound of every row (LawResult.fill_bound), for the Python side's detail
  void fill_bound() { law_.fill_bound(lawout_); }

 private:
  // a QP backend's own ok (QPBackend.solve): nothing binds and u_nom is within the bounds, u = u_nom; any other
  // step builds its QP here (qp.hpp) for Python to solve, or goes to the backend in Python
  int external_step() {
    bool nominal = !lawout_.any_binding;
    for (int j = 0; j < nu_ && nominal; ++j)
      if (!(u_lo_[j] <= ws_.u_nom[j] && ws_.u_nom[j] <= u_hi_[j])) nominal = false;
    if (!nominal) return qp_ ? qp_build() : (predicting_ ? to_numpy() : NEEDS_BACKEND);
    for (int j = 0; j < nu_; ++j) ws_.u[j] = ws_.u_nom[j];
    for (int i = 0; i < m_; ++i) ws_.slack[i] = 0.0;
    if (solves_ == 1) solve_time_ = 0.0;
    violation_ = 0.0;
    if (predicting_) return qp_newton(OK);
    status_ = lawout_.any_violated ? RECOVERING : OK;
    return status_;
  }

  int qp_build() {
    if (solves_ == 1) qp_t0_ = std::chrono::steady_clock::now();
    if (!qp_->build(A_e_, ws_.z_nom, ws_.u_nom, law_, lawout_)) return predicting_ ? to_numpy() : NEEDS_BACKEND;
    return NEEDS_SOLVE;
  }

  // a QP step's prediction iteration (SafetyFilter._newton; the analytic backend's is newton()): after a solve
  // the QP met, predict at its command; while the true h two steps ahead exceeds the model by more than
  // PREDICTION_TOL, install the model at the command and solve again (the nominal command, or another QP for
  // Python to solve: NEEDS_SOLVE), NEWTON_SOLVES solves in all
  int qp_newton(int status) {
    constexpr double tol = 1e-13;  // prediction.PREDICTION_TOL
    constexpr int solves_max = 3;  // prediction.NEWTON_SOLVES
    if (finite_command()) {
      pred_evaluate_at();
      const double miss = pred_residual(tol);
      if (miss > tol) {
        if (solves_ < solves_max) {
          pred_install();
          nominal_z(A_e_, b_e_);
          law_.evaluate(ws_.h, hdot_e_, ws_.z_nom, lawout_);
          ++solves_;
          return external_step();
        }
        pred_failed_ = true;
        pred_miss_ = miss;
      }
    }
    predicting_ = false;
    ++predicted_steps_;
    if (status == OK) {  // the nominal command (u = u_nom: nothing binds)
      status_ = status;
      if (pred_failed_) {
        fallback_status_ = status;
        status_ = INACCURATE;
      } else if (lawout_.any_violated) {
        status_ = RECOVERING;
      }
      return status_;
    }
    return qp_finish(status);
  }

 public:
  // a QPBackend's step in the core (qp.hpp); the solve is Python's, between the step and qp_result
  void set_qp(const QPConfig& c, const QPArrays& a) { qp_ = std::make_unique<QPStage>(c, a, u_lo_.data(), u_hi_.data()); }
  bool has_qp() const { return static_cast<bool>(qp_); }
  int qp_rounds() const { return qp_ ? qp_->rounds() : 0; }

  // the solver's du (nu,): another solve, Python's resume, or the step's status after the filter's checks
  // (SafetyFilter._solve_and_check on a corrected QP step)
  int qp_result(const double* x, std::ptrdiff_t stride) {
    const int r = qp_->take(x, stride, ws_.u, b_e_);
    if (r > 0) return NEEDS_SOLVE;
    if (r < 0) return NEEDS_RESUME;
    solve_time_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - qp_t0_).count();
    for (int i = 0; i < m_; ++i) ws_.slack[i] = 0.0;
    violation_ = qp_->violation();
    if (predicting_) return qp_newton(CORRECTED);
    return qp_finish(CORRECTED);
  }

  // a predicted QP step the core cannot finish (Python's resume of the QP): the numpy engine's step
  int abandon() { return to_numpy(); }
  bool predicting() const { return predicting_; }
  long predicted_steps() const { return predicted_steps_; }
  long numpy_steps() const { return numpy_steps_; }

 private:
  // the filter's checks of a QP command the core took (SafetyFilter._solve_and_check)
  int qp_finish(int status) {
    if (!finite_command()) return last_resort(status);
    if (qp_->plain()) {  // the backend measured on u itself (its miss), within the tolerance
      const double miss = violation_ > 0.0 ? violation_ : 0.0;
      violation_ = violation_ > miss ? violation_ : miss;
    } else {
      status = measure(status);
    }
    if (pred_failed_ && status == CORRECTED) {
      fallback_status_ = status;
      status = INACCURATE;  // the detail names the rows (Python: prediction_missed)
    }
    if (lawout_.any_violated && status == CORRECTED) status = RECOVERING;
    status_ = status;
    return status;
  }

 private:
  // |q|^2 - 1 within ((1 + 1e-6)^2 - 1), as CartesianSystem.validate_state
  static constexpr double kQuatTol2 = (1.0 + 1e-6) * (1.0 + 1e-6) - 1.0;

  int fail(int note) {
    note_ = note;
    status_ = FALLBACK;
    return -1;
  }

  bool any_active() const {
    for (int i = 0; i < m_; ++i)
      if (ws_.active[i]) return true;
    return false;
  }

  bool finite_command() const {
    for (int j = 0; j < nu_; ++j)
      if (!std::isfinite(ws_.u[j])) return false;
    return true;
  }

  // a non-finite command: brake to rest in one step (system.brake) when there is a dt, else u = 0
  int last_resort(int status) {
    fallback_status_ = status;
    note_ = NOTE_FALLBACK;
    for (int i = 0; i < m_; ++i) ws_.slack[i] = 0.0;
    violation_ = kNoViolation;
    status_ = FALLBACK;
    return FALLBACK;
  }

  // the step's violation measured on the returned u (SafetyFilter._measure); inaccurate when it misses
  int measure(int status) {
    double v = 0.0;
    bool any = false;
    for (int i = 0; i < m_; ++i) {
      if (!ws_.active[i] || ws_.violated[i]) continue;
      double z = 0.0;
      const double* a = A_e_ + static_cast<std::ptrdiff_t>(i) * nu_;
      for (int j = 0; j < nu_; ++j) z += a[j] * ws_.u[j];
      z = z + b_e_[i] - ws_.zhat[i];
      v = any ? std::max(v, z) : z;
      any = true;
    }
    double measured = v > 0.0 ? v : 0.0;
    if (external_)  // a QP's input bounds (SafetyFilter._measure)
      for (int j = 0; j < nu_; ++j) measured = std::max(std::max(measured, ws_.u[j] - u_hi_[j]), u_lo_[j] - ws_.u[j]);
    measured_ = measured;
    violation_ = violation_ >= 0.0 ? std::max(violation_, measured) : measured;
    const bool claims_met = status == OK || status == CORRECTED || (status == RECOVERING && !lawout_.any_violated);
    if (measured > check_tol_ && claims_met) {
      note_ = NOTE_INACCURATE;
      fallback_status_ = status;
      return INACCURATE;
    }
    return status;
  }

 public:
  static constexpr double kNoViolation = -1.0;

 private:
  int m_, nu_;
  std::vector<Block> blocks_;
  std::vector<RowView> views_;
  Law law_;
  Analytic backend_;
  double dt_, check_tol_;
  Workspace ws_;
  bool external_;
  std::vector<double> u_lo_, u_hi_;
  LawOut lawout_{};
  PredictionWindow window_;
  std::unique_ptr<CartesianPrediction<Block>> pred_;
  std::unique_ptr<ManipulatorPrediction<Block>> mpred_;
  std::unique_ptr<Kinematics> kin_;  // a manipulator's kinematics, when the core computes them
  double *A_e_ = nullptr, *b_e_ = nullptr, *hdot_e_ = nullptr;  // the rows the backend enforces
  std::vector<unsigned char> pred_missed_;
  std::unique_ptr<QPStage> qp_;
  std::chrono::steady_clock::time_point qp_t0_{};
  bool pred_failed_ = false, predicting_ = false;  // predicting_: a predicted QP step between its solves
  int solves_ = 0;                                 // the backend solves of this step so far (a QP's)
  long predicted_steps_ = 0, numpy_steps_ = 0;     // steps the core predicted, steps it handed to numpy
  std::vector<double> u_prev_;                     // the last command (a predicted step's linearization point)
  double pred_miss_ = 0.0;
  int note_ = NOTE_NONE, status_ = OK, fallback_status_ = OK;
  double violation_ = 0.0, measured_ = 0.0, solve_time_ = 0.0;
};

}  // namespace sfcore
