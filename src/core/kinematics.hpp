// The robot's kinematics of one step, in C++ with Pinocchio (systems/manipulator.py: ManipulatorKinematics is
// the reference and documents the conventions): the joint Jacobians and their time variation in one pass
// (computeJointJacobiansTimeVariation), then the controlled frame's pose, its LOCAL_WORLD_ALIGNED Jacobian J
// (rows [linear; angular]), twist J v and classical drift dJ v (the frame's acceleration at zero joint
// acceleration; getFrameJacobianTimeVariation in LOCAL_WORLD_ALIGNED is the time derivative of J), and the
// points of the robot's body spheres (body.hpp). The model comes from the Python side's pinocchio.Model by its
// own serialization (saveToString), so the two sides share no object; this one has its own Data. Every
// buffer is sized once: a step allocates nothing.
#pragma once

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

namespace sfcore {

// The world points of one set of body spheres (BodySpheres): sphere i sits at offset o_i in the frame of its
// slot (an index into Kinematics::frames). With r = R_f o, p = p_f + r and the frame's J_f = [J_v; J_w] and
// drift [a_f; alpha_f] = dJ_f v: J_p = J_v - [r]x J_w, pdot = J_p v, drift_p = a_f + alpha_f x r + w x (w x r).
struct BodyPoints {
  std::vector<int> slot;        // (n,)
  std::vector<double> offset;   // (n, 3)
  std::vector<double> radius;   // (n,)
  std::vector<double> p, pdot, drift;  // (n, 3) each, written every step
  std::vector<double> Jp;       // (n, 3, nv) row-major, written every step
  int size() const { return static_cast<int>(radius.size()); }
  const double* J(int i, int nv) const { return Jp.data() + static_cast<std::ptrdiff_t>(i) * 3 * nv; }
};

// The robot's kinematics (Pinocchio's model and data live in kinematics.cpp, the one translation unit that
// includes Pinocchio: the rest of the core compiles without its headers).
// The Pinocchio version the core was built against (PINOCCHIO_VERSION).
const char* pinocchio_version();

class Kinematics {
 public:
  // model_text: pinocchio.Model.saveToString(); frame: the controlled frame's index in that model
  Kinematics(const std::string& model_text, int frame);
  ~Kinematics();
  Kinematics(const Kinematics&) = delete;
  Kinematics& operator=(const Kinematics&) = delete;

  int nq() const;
  int nv() const;
  int nframes() const;
  // A set of body spheres on frames of the model; returns its index (BodyPoints of bodies()).
  int add_body(const std::vector<int>& frame_ids, std::vector<double> offset, std::vector<double> radius);
  // Everything of the step at (q, v): q (nq,), v (nv,), contiguous.
  void compute(const double* q, const double* v);

  const double* position() const;
  const double* rotation() const;  // row-major
  const double* twist() const;
  const double* drift() const;
  const double* jacobian() const;  // (6, nv) row-major
  const std::vector<BodyPoints>& bodies() const;

  // The discrete law's predicted configurations (systems/manipulator.py: ManipulatorPredictor), on a Data of
  // their own. predict_next: q1 = integrate(q, T v) (the frame's pose and the body points' positions: the rows'
  // h there is all the prediction reads); predict_after: q2 = integrate(q1, T (v + T u)) after predict_next
  // (pose, the frame Jacobian J(q2), the body points' positions and Jacobians, pdot = J_p v2; no drift).
  void predict_next(const double* q, const double* v, double T);
  void predict_after(const double* u);
  const double* pred_position() const;
  const double* pred_rotation() const;  // row-major
  const double* pred_jacobian() const;  // (6, nv) row-major, after predict_after
  const double* pred_q() const;         // q1 after predict_next, q2 after predict_after
  const double* pred_v() const;         // v, then v2 = v + T u
  const std::vector<BodyPoints>& pred_bodies() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sfcore
