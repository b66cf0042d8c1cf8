// The robot's kinematics with Pinocchio (kinematics.hpp documents them): with model_text.cpp, the translation units
// of the core that include Pinocchio's headers (they take most of the build's time: compiled beside the bindings).
#include "kinematics.hpp"

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/multibody.hpp>

#include <stdexcept>

#include "model_text.hpp"

namespace sfcore {

using Matrix6x = Eigen::Matrix<double, 6, Eigen::Dynamic>;

struct Kinematics::Impl {
  Impl(const std::string& model_text, int frame) {
    load_model_text(model_, model_text);
    data_ = pinocchio::Data(model_);
    if (frame < 0 || frame >= model_.nframes) throw std::out_of_range("the controlled frame is not in the model");
    frame_ = static_cast<pinocchio::FrameIndex>(frame);
    nq_ = model_.nq;
    nv_ = model_.nv;
    J_ = Matrix6x::Zero(6, nv_);  // (the frame functions write the columns of the supporting joints only)
    dJ_ = Matrix6x::Zero(6, nv_);
    Jrow_.assign(6 * static_cast<std::size_t>(nv_), 0.0);
  }

  int nq() const { return nq_; }
  int nv() const { return nv_; }
  int nframes() const { return model_.nframes; }

  // A set of body spheres on frames of the model; returns its index (BodyPoints of bodies()).
  int add_body(const std::vector<int>& frame_ids, std::vector<double> offset, std::vector<double> radius) {
    BodyPoints b;
    for (int id : frame_ids) {
      if (id < 0 || id >= model_.nframes) throw std::out_of_range("a body sphere's frame is not in the model");
      int slot = -1;
      for (std::size_t k = 0; k < frames_.size(); ++k)
        if (frames_[k] == static_cast<pinocchio::FrameIndex>(id)) slot = static_cast<int>(k);
      if (slot < 0) {  // each distinct frame is evaluated once per step, whatever number of spheres it carries
        slot = static_cast<int>(frames_.size());
        frames_.push_back(static_cast<pinocchio::FrameIndex>(id));
        fJ_.push_back(Matrix6x::Zero(6, nv_));
        fdJ_.push_back(Matrix6x::Zero(6, nv_));
        fw_.emplace_back(Eigen::Vector3d::Zero());
        fa_.emplace_back(Eigen::Matrix<double, 6, 1>::Zero());
      }
      b.slot.push_back(slot);
    }
    const std::size_t n = b.slot.size();
    b.offset = std::move(offset);
    b.radius = std::move(radius);
    b.p.assign(3 * n, 0.0);
    b.pdot.assign(3 * n, 0.0);
    b.drift.assign(3 * n, 0.0);
    b.Jp.assign(3 * n * static_cast<std::size_t>(nv_), 0.0);
    bodies_.push_back(b);
    pbodies_.push_back(std::move(b));
    return static_cast<int>(bodies_.size()) - 1;
  }

  // Everything of the step at (q, v): q (nq,), v (nv,), contiguous.
  void compute(const double* q, const double* v) {
    const Eigen::Map<const Eigen::VectorXd> qm(q, nq_), vm(v, nv_);
    pinocchio::computeJointJacobiansTimeVariation(model_, data_, qm, vm);
    // (getFrameJacobian also writes data.oMf of the frame: the pose below)
    pinocchio::getFrameJacobian(model_, data_, frame_, pinocchio::LOCAL_WORLD_ALIGNED, J_);
    pinocchio::getFrameJacobianTimeVariation(model_, data_, frame_, pinocchio::LOCAL_WORLD_ALIGNED, dJ_);
    twist_.noalias() = J_ * vm;
    drift_.noalias() = dJ_ * vm;
    const pinocchio::SE3& M = data_.oMf[frame_];
    for (int i = 0; i < 3; ++i) {
      p_[i] = M.translation()[i];
      for (int j = 0; j < 3; ++j) R_[3 * i + j] = M.rotation()(i, j);
    }
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < nv_; ++j) Jrow_[static_cast<std::size_t>(i) * nv_ + j] = J_(i, j);
    if (!bodies_.empty()) body_points(vm);
  }

  const double* position() const { return p_; }
  const double* rotation() const { return R_; }  // row-major
  const double* twist() const { return twist_.data(); }
  const double* drift() const { return drift_.data(); }
  const double* jacobian() const { return Jrow_.data(); }  // (6, nv) row-major
  const std::vector<BodyPoints>& bodies() const { return bodies_; }

  // the prediction (kinematics.hpp): the configuration update of Manipulator._integrate (pinocchio.integrate,
  // which is plain addition on revolute and prismatic joints), on pdata_
  void predict_next(const double* q, const double* v, double T) {
    if (pdata_ == nullptr) {  // (allocated on the first prediction: a filter that never predicts has none)
      pdata_ = std::make_unique<pinocchio::Data>(model_);
      q1_ = Eigen::VectorXd::Zero(nq_); q2_ = Eigen::VectorXd::Zero(nq_);
      v1_ = Eigen::VectorXd::Zero(nv_); v2_ = Eigen::VectorXd::Zero(nv_); dq_ = Eigen::VectorXd::Zero(nv_);
      pJ_ = Matrix6x::Zero(6, nv_);
      pJrow_.assign(6 * static_cast<std::size_t>(nv_), 0.0);
    }
    T_ = T;
    const Eigen::Map<const Eigen::VectorXd> qm(q, nq_), vm(v, nv_);
    v1_ = vm;
    dq_ = T * vm;
    pinocchio::integrate(model_, qm, dq_, q1_);
    pinocchio::framesForwardKinematics(model_, *pdata_, q1_);
    pose_of(pdata_->oMf[frame_]);
    pq_ = q1_.data();
    pv_ = v1_.data();
    for (BodyPoints& b : pbodies_) {
      for (int i = 0; i < b.size(); ++i) {
        const pinocchio::SE3& M = pdata_->oMf[frames_[b.slot[i]]];
        point(M, &b.offset[3 * i], &b.p[3 * i]);
      }
    }
  }

  void predict_after(const double* u) {
    const Eigen::Map<const Eigen::VectorXd> um(u, nv_);
    v2_ = v1_ + T_ * um;
    dq_ = T_ * v2_;
    pinocchio::integrate(model_, q1_, dq_, q2_);
    pinocchio::computeJointJacobians(model_, *pdata_, q2_);
    pinocchio::getFrameJacobian(model_, *pdata_, frame_, pinocchio::LOCAL_WORLD_ALIGNED, pJ_);
    pose_of(pdata_->oMf[frame_]);
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < nv_; ++j) pJrow_[static_cast<std::size_t>(i) * nv_ + j] = pJ_(i, j);
    pq_ = q2_.data();
    pv_ = v2_.data();
    if (pbodies_.empty()) return;
    for (std::size_t k = 0; k < frames_.size(); ++k)
      pinocchio::getFrameJacobian(model_, *pdata_, frames_[k], pinocchio::LOCAL_WORLD_ALIGNED, fJ_[k]);
    for (BodyPoints& b : pbodies_) {
      for (int i = 0; i < b.size(); ++i) {
        const int k = b.slot[i];
        const pinocchio::SE3& M = pdata_->oMf[frames_[k]];
        point(M, &b.offset[3 * i], &b.p[3 * i]);
        jacobian_of(M, &b.offset[3 * i], fJ_[k], b.Jp.data() + static_cast<std::ptrdiff_t>(i) * 3 * nv_);
        const double* Jp = b.Jp.data() + static_cast<std::ptrdiff_t>(i) * 3 * nv_;
        for (int a = 0; a < 3; ++a) {
          double s = 0.0;
          for (int j = 0; j < nv_; ++j) s += Jp[a * nv_ + j] * v2_[j];
          b.pdot[3 * i + a] = s;
        }
      }
    }
  }

  const double* pred_position() const { return pp_; }
  const double* pred_rotation() const { return pR_; }
  const double* pred_jacobian() const { return pJrow_.data(); }
  const double* pred_q() const { return pq_; }
  const double* pred_v() const { return pv_; }
  const std::vector<BodyPoints>& pred_bodies() const { return pbodies_; }

  void pose_of(const pinocchio::SE3& M) {
    for (int i = 0; i < 3; ++i) {
      pp_[i] = M.translation()[i];
      for (int j = 0; j < 3; ++j) pR_[3 * i + j] = M.rotation()(i, j);
    }
  }

  // a body sphere's centre p = p_f + R o (as body_points); returns p
  static const double* point(const pinocchio::SE3& M, const double* o, double* p) {
    const Eigen::Matrix3d& R = M.rotation();
    for (int a = 0; a < 3; ++a) p[a] = M.translation()[a] + (R(a, 0) * o[0] + R(a, 1) * o[1] + R(a, 2) * o[2]);
    return p;
  }

  // its Jacobian J_v - [r]x J_w (as body_points)
  void jacobian_of(const pinocchio::SE3& M, const double* o, const Matrix6x& J, double* Jp) const {
    const Eigen::Matrix3d& R = M.rotation();
    double r[3];
    for (int a = 0; a < 3; ++a) r[a] = R(a, 0) * o[0] + R(a, 1) * o[1] + R(a, 2) * o[2];
    for (int j = 0; j < nv_; ++j) {
      const double wx = J(3, j), wy = J(4, j), wz = J(5, j);
      Jp[j] = J(0, j) - (r[1] * wz - r[2] * wy);
      Jp[nv_ + j] = J(1, j) - (r[2] * wx - r[0] * wz);
      Jp[2 * nv_ + j] = J(2, j) - (r[0] * wy - r[1] * wx);
    }
  }

  void body_points(const Eigen::Map<const Eigen::VectorXd>& v) {
    for (std::size_t k = 0; k < frames_.size(); ++k) {
      pinocchio::getFrameJacobian(model_, data_, frames_[k], pinocchio::LOCAL_WORLD_ALIGNED, fJ_[k]);
      pinocchio::getFrameJacobianTimeVariation(model_, data_, frames_[k], pinocchio::LOCAL_WORLD_ALIGNED, fdJ_[k]);
      fa_[k].noalias() = fdJ_[k] * v;
      fw_[k].noalias() = fJ_[k].bottomRows<3>() * v;
    }
    for (BodyPoints& b : bodies_) {
      for (int i = 0; i < b.size(); ++i) {
        const int k = b.slot[i];
        const pinocchio::SE3& M = data_.oMf[frames_[k]];
        const double* o = &b.offset[3 * i];
        const Eigen::Matrix3d& R = M.rotation();
        double r[3];
        for (int a = 0; a < 3; ++a) r[a] = R(a, 0) * o[0] + R(a, 1) * o[1] + R(a, 2) * o[2];
        const Matrix6x& J = fJ_[k];
        double* Jp = b.Jp.data() + static_cast<std::ptrdiff_t>(i) * 3 * nv_;
        for (int j = 0; j < nv_; ++j) {  // J_v - [r]x J_w, column by column: J_v - r x J_w
          const double wx = J(3, j), wy = J(4, j), wz = J(5, j);
          Jp[j] = J(0, j) - (r[1] * wz - r[2] * wy);
          Jp[nv_ + j] = J(1, j) - (r[2] * wx - r[0] * wz);
          Jp[2 * nv_ + j] = J(2, j) - (r[0] * wy - r[1] * wx);
        }
        double* p = &b.p[3 * i];
        double* pd = &b.pdot[3 * i];
        double* dr = &b.drift[3 * i];
        for (int a = 0; a < 3; ++a) {
          p[a] = M.translation()[a] + r[a];
          double s = 0.0;
          for (int j = 0; j < nv_; ++j) s += Jp[a * nv_ + j] * v[j];
          pd[a] = s;
        }
        const Eigen::Vector3d& w = fw_[k];
        const double* al = fa_[k].data() + 3;
        const double wr[3] = {w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]};
        dr[0] = fa_[k][0] + (al[1] * r[2] - al[2] * r[1]) + (w[1] * wr[2] - w[2] * wr[1]);
        dr[1] = fa_[k][1] + (al[2] * r[0] - al[0] * r[2]) + (w[2] * wr[0] - w[0] * wr[2]);
        dr[2] = fa_[k][2] + (al[0] * r[1] - al[1] * r[0]) + (w[0] * wr[1] - w[1] * wr[0]);
      }
    }
  }

  pinocchio::Model model_;
  pinocchio::Data data_;
  pinocchio::FrameIndex frame_ = 0;
  int nq_ = 0, nv_ = 0;
  Matrix6x J_, dJ_;
  Eigen::Matrix<double, 6, 1> twist_ = Eigen::Matrix<double, 6, 1>::Zero(), drift_ = Eigen::Matrix<double, 6, 1>::Zero();
  double p_[3] = {0, 0, 0}, R_[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  std::vector<double> Jrow_;
  // the distinct frames the body spheres sit on, with their J, dJ, w = J_w v and [a; alpha] = dJ v
  std::vector<pinocchio::FrameIndex> frames_;
  std::vector<Matrix6x> fJ_, fdJ_;
  std::vector<Eigen::Vector3d> fw_;
  std::vector<Eigen::Matrix<double, 6, 1>> fa_;
  std::vector<BodyPoints> bodies_;
  // the prediction's (predict_next, predict_after)
  std::unique_ptr<pinocchio::Data> pdata_;
  Eigen::VectorXd q1_, q2_, v1_, v2_, dq_;
  Matrix6x pJ_;
  std::vector<double> pJrow_;
  double T_ = 0.0, pp_[3] = {0, 0, 0}, pR_[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const double *pq_ = nullptr, *pv_ = nullptr;
  std::vector<BodyPoints> pbodies_;
};


const char* pinocchio_version() { return PINOCCHIO_VERSION; }

Kinematics::Kinematics(const std::string& model_text, int frame) : impl_(std::make_unique<Impl>(model_text, frame)) {}
Kinematics::~Kinematics() = default;
int Kinematics::nq() const { return impl_->nq(); }
int Kinematics::nv() const { return impl_->nv(); }
int Kinematics::nframes() const { return impl_->nframes(); }
int Kinematics::add_body(const std::vector<int>& frame_ids, std::vector<double> offset, std::vector<double> radius) {
  return impl_->add_body(frame_ids, std::move(offset), std::move(radius));
}
void Kinematics::compute(const double* q, const double* v) { impl_->compute(q, v); }
const double* Kinematics::position() const { return impl_->position(); }
const double* Kinematics::rotation() const { return impl_->rotation(); }
const double* Kinematics::twist() const { return impl_->twist(); }
const double* Kinematics::drift() const { return impl_->drift(); }
const double* Kinematics::jacobian() const { return impl_->jacobian(); }
const std::vector<BodyPoints>& Kinematics::bodies() const { return impl_->bodies(); }
void Kinematics::predict_next(const double* q, const double* v, double T) { impl_->predict_next(q, v, T); }
void Kinematics::predict_after(const double* u) { impl_->predict_after(u); }
const double* Kinematics::pred_position() const { return impl_->pred_position(); }
const double* Kinematics::pred_rotation() const { return impl_->pred_rotation(); }
const double* Kinematics::pred_jacobian() const { return impl_->pred_jacobian(); }
const double* Kinematics::pred_q() const { return impl_->pred_q(); }
const double* Kinematics::pred_v() const { return impl_->pred_v(); }
const std::vector<BodyPoints>& Kinematics::pred_bodies() const { return impl_->pred_bodies(); }

}  // namespace sfcore
