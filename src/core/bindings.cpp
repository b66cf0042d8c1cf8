// The Python bindings of the compiled core: conversions only (the logic is in the headers).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <initializer_list>
#include <memory>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/ndarraytypes.h>  // the arrays' fields (step_fast); no numpy API call, no import_array

#include "step.hpp"

namespace nb = nanobind;
using namespace sfcore;

using F64 = nb::ndarray<double, nb::device::cpu>;
using ConstF64 = nb::ndarray<const double, nb::ndim<1>, nb::device::cpu>;
using In = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;  // a parameter array (read-only is fine)
using Bool = nb::ndarray<bool, nb::device::cpu>;
using Mat2 = nb::ndarray<const double, nb::ndim<2>, nb::device::cpu>;

namespace {

std::vector<double> to_vector(const In& a) {
  const double* d = a.data();
  return std::vector<double>(d, d + a.size());
}

void copy3(double out[3], const In& a) {
  for (int i = 0; i < 3; ++i) out[i] = a.data()[i];
}

// a float64 C-contiguous array that the core reads by pointer every step (the constraint's live geometry):
// kept alive by the filter
const double* live(nb::handle h, std::size_t size, std::vector<nb::object>& keep, const char* what) {
  In a = nb::cast<In>(h);
  if (a.size() != size) throw nb::value_error((std::string(what) + ": an array of another size").c_str());
  keep.push_back(nb::borrow(h));
  return a.data();
}

Obstacle to_obstacle(const nb::tuple& spec, std::vector<nb::object>& keep) {
  const std::string kind = nb::cast<std::string>(spec[0]);
  Obstacle o;
  if (kind == "linear") {  // ("linear", S (k, 3), d, d_velocity, d_acceleration)
    o.kind = Obstacle::LINEAR;
    o.S = to_vector(nb::cast<In>(spec[1]));
    o.k = static_cast<int>(o.S.size() / 3);
    for (int q = 0; q < o.k; ++q)
      o.Snorm.push_back(std::sqrt(o.S[3 * q] * o.S[3 * q] + o.S[3 * q + 1] * o.S[3 * q + 1] +
                                  o.S[3 * q + 2] * o.S[3 * q + 2]));
    o.d = live(spec[2], o.k, keep, "d");
    o.dv = live(spec[3], o.k, keep, "d_velocity");
    o.da = live(spec[4], o.k, keep, "d_acceleration");
    return o;
  }
  if (kind == "out" || kind == "in") {  // (kind, center (k, 3), velocity, acceleration, radius (k,))
    o.kind = kind == "in" ? Obstacle::KEEP_IN : Obstacle::KEEP_OUT;
    o.k = static_cast<int>(nb::cast<In>(spec[4]).size());
    o.C = live(spec[1], 3 * o.k, keep, "center");
    o.Cv = live(spec[2], 3 * o.k, keep, "velocity");
    o.Ca = live(spec[3], 3 * o.k, keep, "acceleration");
    o.R = live(spec[4], o.k, keep, "radius");
    return o;
  }
  if (kind == "box") {  // ("box", lower (3,), upper (3,), velocity (3,), acceleration (3,))
    o.kind = Obstacle::BOX;
    o.k = 1;
    o.lo = live(spec[1], 3, keep, "lower");
    o.hi = live(spec[2], 3, keep, "upper");
    o.bv = live(spec[3], 3, keep, "velocity");
    o.ba = live(spec[4], 3, keep, "acceleration");
    return o;
  }
  throw nb::value_error(("unknown obstacle kind: " + kind).c_str());
}

Block to_block(const nb::tuple& spec, Kinematics* kin, std::vector<nb::object>& keep) {
  const std::string kind = nb::cast<std::string>(spec[0]);
  if (kind == "arm" || kind == "self") {
    if (kin == nullptr) throw nb::value_error("body rows need the robot's kinematics in the core");
    const int body = nb::cast<int>(spec[1]);
    if (body < 0 || body >= static_cast<int>(kin->bodies().size())) throw nb::value_error("no such body");
    const int n = kin->bodies()[body].size();
    if (kind == "arm") {  // ("arm", body, margin, [obstacle specs])
      ArmRows rows;
      rows.body = body; rows.n = n; rows.nv = kin->nv();
      rows.margin = nb::cast<double>(spec[2]);
      for (nb::handle o : nb::cast<nb::list>(spec[3])) rows.obstacles.push_back(to_obstacle(nb::cast<nb::tuple>(o), keep));
      return rows;
    }
    SelfRows rows;  // ("self", body, margin, pairs (P, 2) int64)
    rows.body = body; rows.nv = kin->nv();
    rows.margin = nb::cast<double>(spec[2]);
    auto a = nb::cast<nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu>>(spec[3]);
    rows.pairs.assign(a.data(), a.data() + a.size());
    for (int i : rows.pairs)
      if (i < 0 || i >= n) throw nb::value_error("a pair's sphere index is out of range");
    return rows;
  }
  if (kind == "linear") {
    LinearRows rows;
    rows.S = to_vector(nb::cast<In>(spec[1]));
    rows.k = static_cast<int>(rows.S.size() / 3);
    const size_t k = static_cast<size_t>(rows.k);
    rows.d = live(spec[2], k, keep, "d");
    rows.dv = live(spec[3], k, keep, "d_velocity");
    rows.da = live(spec[4], k, keep, "d_acceleration");
    return rows;
  }
  if (kind == "sphere") {
    SphereRows rows;
    rows.r = to_vector(nb::cast<In>(spec[2]));
    const size_t k3 = 3 * rows.r.size();
    rows.C = live(spec[1], k3, keep, "center");
    rows.sign = nb::cast<double>(spec[3]);
    rows.zone = to_vector(nb::cast<In>(spec[4]));
    rows.V = live(spec[5], k3, keep, "velocity");
    rows.Acc = live(spec[6], k3, keep, "acceleration");
    return rows;
  }
  if (kind == "cone") {
    ConeRows rows;
    copy3(rows.axis, nb::cast<In>(spec[1]));
    copy3(rows.ref, nb::cast<In>(spec[2]));
    copy3(rows.across, nb::cast<In>(spec[3]));
    rows.max_angle = nb::cast<double>(spec[4]);
    rows.zone = nb::cast<double>(spec[5]);
    rows.far = nb::cast<bool>(spec[6]);
    return rows;
  }
  if (kind == "joint") {
    JointRows rows;
    auto ints = [](nb::handle h) { auto a = nb::cast<nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu>>(h);
                                   return std::vector<int>(a.data(), a.data() + a.size()); };
    rows.gather = ints(spec[1]);
    rows.col = ints(spec[2]);
    rows.sign = to_vector(nb::cast<In>(spec[3]));
    rows.offset = to_vector(nb::cast<In>(spec[4]));
    rows.velocity = nb::cast<bool>(spec[5]);
    return rows;
  }
  throw nb::value_error(("unknown row block kind: " + kind).c_str());
}

LawParams to_law(const nb::dict& d) {
  LawParams p;
  const std::string kind = nb::cast<std::string>(d["kind"]);
  if (kind == "conventional") p.kind = LawKind::Conventional;
  else if (kind == "reduced") p.kind = LawKind::Reduced;
  else if (kind == "reduced-paper") p.kind = LawKind::ReducedPaper;
  else if (kind == "discrete") p.kind = LawKind::Discrete;
  else if (kind == "cbf") p.kind = LawKind::CBF;
  else throw nb::value_error(("unknown law kind: " + kind).c_str());
  p.dt = nb::cast<double>(d["dt"]);
  p.recovery = nb::cast<bool>(d["recovery"]);
  p.n = nb::cast<int>(d["n"]);
  p.g = nb::cast<double>(d["g"]);
  p.gamma_min = nb::cast<double>(d["gamma_min"]);
  p.k0 = nb::cast<double>(d["k0"]);
  p.k1 = nb::cast<double>(d["k1"]);
  p.alpha = nb::cast<double>(d["alpha"]);
  p.p1 = nb::cast<double>(d["p1"]);
  return p;
}

// The compiled filter with the arrays it writes kept alive.
struct PyFilter {
  std::vector<nb::object> keep;
  std::unique_ptr<Filter> core;
  std::vector<double> jrow;  // the Jacobian, row-major
  std::vector<double> qbuf, vbuf;  // the joint state, contiguous
  size_t nq = 0;
  bool released_gil = false;  // the last step ran without the GIL (checked inside it)
  const double* ws_h = nullptr;  // the rows' h and the law's violated flags (a recovering step's pending detail)
  const unsigned char* ws_violated = nullptr;

  // robot: None, or (model text from pinocchio.Model.saveToString(), frame id, [(frame ids, offsets, radii)]
  // of each set of body spheres): the core then computes the kinematics (step_joint)
  PyFilter(nb::list blocks, nb::dict law, In gamma, nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> rd,
           In tol, double rcond, double dt, double check_tol, nb::dict ws, bool external, In u_lo, In u_hi,
           nb::object robot) {
    auto f = [&](const char* name) {
      F64 a = nb::cast<F64>(ws[name]);
      keep.push_back(ws[name]);
      return a.data();
    };
    auto flags = [&](const char* name) {
      Bool a = nb::cast<Bool>(ws[name]);
      keep.push_back(ws[name]);
      return reinterpret_cast<unsigned char*>(a.data());
    };
    Workspace w{f("u_nom"), f("u"), f("h"), f("hdot"), f("phi"), f("z_nom"), f("zhat"), f("z_law"), f("slack"),
                flags("active"), flags("binding"), flags("violated"), f("A"), f("b"), f("bound"), f("G"), f("c"),
                nb::cast<int>(ws["task_rows"]), nb::cast<bool>(ws["identity_jacobian"])};
    ws_h = w.h;
    ws_violated = w.violated;
    std::unique_ptr<Kinematics> kin;
    if (!robot.is_none()) {
      auto r = nb::cast<nb::tuple>(robot);
      kin = std::make_unique<Kinematics>(nb::cast<std::string>(r[0]), nb::cast<int>(r[1]));
      for (nb::handle b : nb::cast<nb::list>(r[2])) {
        auto t = nb::cast<nb::tuple>(b);
        auto ids = nb::cast<nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu>>(t[0]);
        std::vector<double> off = to_vector(nb::cast<In>(t[1])), rad = to_vector(nb::cast<In>(t[2]));
        if (off.size() != 3 * ids.size() || rad.size() != ids.size())
          throw nb::value_error("body spheres: frame ids (n,), offsets (n, 3) and radii (n,) of one n");
        kin->add_body(std::vector<int>(ids.data(), ids.data() + ids.size()), std::move(off), std::move(rad));
      }
    }
    std::vector<Block> bl;
    for (nb::handle spec : blocks) bl.push_back(to_block(nb::cast<nb::tuple>(spec), kin.get(), keep));
    std::vector<int> rdv(rd.data(), rd.data() + rd.size());
    const int m = static_cast<int>(gamma.size());
    const int nu = static_cast<int>(nb::cast<F64>(ws["u"]).size());
    nq = nb::cast<size_t>(ws["nq"]);
    jrow.assign(6 * static_cast<size_t>(nu), 0.0);
    qbuf.assign(nq, 0.0);
    vbuf.assign(static_cast<size_t>(nu), 0.0);
    core = std::make_unique<Filter>(m, nu, std::move(bl), to_law(law), to_vector(gamma), rdv, to_vector(tol), rcond, dt, check_tol, w,
                                  external, to_vector(u_lo), to_vector(u_hi));
    if (kin) {
      if (kin->nv() != nu || static_cast<size_t>(kin->nq()) != nq)
        throw nb::value_error("the robot's model has other sizes than the filter's system");
      core->set_kinematics(std::move(kin));
    }
  }

  // the step on a joint state when the core computes the kinematics (any strides: copied)
  int step_joint(ConstF64 qpos, ConstF64 qvel, ConstF64 u_nom) {
    const size_t nu = core->input_dim();
    if (core->kinematics() == nullptr || qpos.size() != nq || qvel.size() != nu || u_nom.size() != nu) return -2;
    for (size_t i = 0; i < nq; ++i) qbuf[i] = qpos.data()[i * qpos.stride(0)];
    for (size_t i = 0; i < nu; ++i) vbuf[i] = qvel.data()[i * qvel.stride(0)];
    nb::gil_scoped_release release;
    released_gil = PyGILState_Check() == 0;
    return core->step_joint(qbuf.data(), vbuf.data(), u_nom.data(), u_nom.stride(0));
  }

  // -2: an argument of the wrong size (the Python side then steps the numpy engine, whose errors are the reference)
  int step(ConstF64 p, ConstF64 q, ConstF64 twist, ConstF64 u_nom) {
    if (p.size() != 3 || q.size() != 4 || twist.size() != 6 || u_nom.size() != size_t(core->input_dim())) return -2;
    double pc[3], qc[4], tc[6];  // any strides: copied (a state's arrays may be views)
    for (int i = 0; i < 3; ++i) pc[i] = p.data()[i * p.stride(0)];
    for (int i = 0; i < 4; ++i) qc[i] = q.data()[i * q.stride(0)];
    for (int i = 0; i < 6; ++i) tc[i] = twist.data()[i * twist.stride(0)];
    nb::gil_scoped_release release;
    released_gil = PyGILState_Check() == 0;
    return core->step(pc, qc, tc, u_nom.data(), u_nom.stride(0));
  }

  // the Jacobian and rotation in any layout (Pinocchio's are column-major): copied row-major
  int step_frame(ConstF64 p, Mat2 R, ConstF64 twist, Mat2 J, ConstF64 drift, ConstF64 qpos, ConstF64 qvel,
                 ConstF64 u_nom) {
    const size_t nu = core->input_dim();
    if (p.size() != 3 || R.shape(0) != 3 || R.shape(1) != 3 || twist.size() != 6 || J.shape(0) != 6 ||
        J.shape(1) != nu || drift.size() != 6 || qpos.size() != nq || qvel.size() != nu || u_nom.size() != nu)
      return -2;
    auto r = R.view();
    auto jac = J.view();
    double pc[3], tc[6], dc[6];  // any strides: copied (the joint state's arrays may be views)
    for (int i = 0; i < 3; ++i) pc[i] = p.data()[i * p.stride(0)];
    for (int i = 0; i < 6; ++i) tc[i] = twist.data()[i * twist.stride(0)];
    for (int i = 0; i < 6; ++i) dc[i] = drift.data()[i * drift.stride(0)];
    for (size_t i = 0; i < nq; ++i) qbuf[i] = qpos.data()[i * qpos.stride(0)];
    for (size_t i = 0; i < nu; ++i) vbuf[i] = qvel.data()[i * qvel.stride(0)];
    nb::gil_scoped_release release;
    released_gil = PyGILState_Check() == 0;
    double Rm[9];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) Rm[3 * i + j] = r(i, j);
    for (int i = 0; i < 6; ++i)
      for (size_t j = 0; j < nu; ++j) jrow[i * nu + j] = jac(i, j);
    return core->step_frame(pc, Rm, tc, jrow.data(), dc, qbuf.data(), vbuf.data(), u_nom.data(), u_nom.stride(0));
  }

  // a QPBackend's arrays (qp.hpp): the backend's bounds, the compact block, the adapter's own copies (or None)
  void set_qp(nb::dict arrays, nb::dict config) {
    auto f = [&](const char* name) -> double* {
      if (!arrays.contains(name) || arrays[name].is_none()) return nullptr;
      F64 a = nb::cast<F64>(arrays[name]);
      qp_keep.push_back(arrays[name]);
      return a.data();
    };
    auto flags = [&](const char* name) -> unsigned char* {
      if (!arrays.contains(name) || arrays[name].is_none()) return nullptr;
      auto a = nb::cast<nb::ndarray<uint8_t, nb::device::cpu>>(arrays[name]);
      qp_keep.push_back(arrays[name]);
      return reinterpret_cast<unsigned char*>(a.data());
    };
    qp_keep.clear();
    QPArrays a;
    a.upper = f("upper");
    a.lower = f("lower");
    a.Ac = f("Ac");
    a.rows_full = f("rows_full");
    a.select = flags("select");
    a.solver_upper = f("solver_upper");
    a.solver_lower = f("solver_lower");
    a.written = flags("written");
    a.fresh = flags("fresh");
    a.violation = f("violation");
    a.rows = nb::cast<int>(config["rows"]);
    QPConfig c;
    c.m = core->size();
    c.nu = core->input_dim();
    c.nb = nb::cast<int>(config["nb"]);
    c.compact = nb::cast<bool>(config["compact"]);
    c.two_sided = nb::cast<bool>(config["two_sided"]);
    c.solver_two_sided = nb::cast<bool>(config["solver_two_sided"]);
    c.tol = nb::cast<double>(config["tol"]);
    c.solver_inf = nb::cast<double>(config["solver_inf"]);
    c.max_rounds = nb::cast<int>(config["max_rounds"]);
    core->set_qp(c, a);
  }

  int qp_result(ConstF64 x) {
    if (x.size() != size_t(core->input_dim())) return NEEDS_RESUME;  // Python's checks name what it is
    return core->qp_result(x.data(), x.stride(0));
  }

  std::vector<nb::object> qp_keep;

  // ---- the step from Python in one call (SafetyFilter.step's hot path) ----------------------------------------
  // The state's arrays and u_nom are read from their numpy fields (Vec: an exact numpy float64 vector of the right
  // size), anew every step (a state whose arrays were replaced or resized is read as it is now). Anything else is UNTAKEN: Python then takes its own path
  // (the conversions above, or the numpy engine), whose errors and results are the reference. On an ok/corrected
  // step, and a recovering one whose detail is left pending (fill_out), the result given as out= (bound by
  // bind_out) is filled here: the workspace's bytes and its scalars.
  static constexpr int UNTAKEN = -3;  // the arguments are not the plain arrays this path reads
  static constexpr int DONE = 11;     // the step is complete in out

  nb::object ndarray_type, state_type;  // numpy.ndarray; CartesianState (step) or JointState (step_joint)
  nb::object names[4];                  // the state's array attributes: position, quaternion, twist / q, v
  bool joint = false;
  nb::object statuses[3];               // Status.OK, Status.CORRECTED, Status.RECOVERING
  // a recovering step (its detail composed when first read, from what the step keeps): the filter's LawResult
  // (its flags, as SafetyFilter._compiled_detail sets them), its filler, the row labels; bounded: the backend has
  // input bounds (then only a step whose rows are all within their reach, reach_clear, leaves its detail pending)
  nb::object law_out, filler, labels;
  bool bounded = false;
  nb::object attr_any_violated, attr_any_binding, attr_bound_ready, attr_filler;
  nb::object out_obj, out_buf, ws_buf;  // the bound result, its byte buffer, the workspace's
  unsigned char* out_bytes = nullptr;
  const unsigned char* ws_bytes = nullptr;
  std::size_t n_bytes = 0;
  nb::object attr_status, attr_solve_time, attr_detail, attr_violation, attr_pending;

  void bind_fast(nb::handle ndarray, nb::handle state, nb::tuple attrs, nb::handle ok, nb::handle corrected,
                 nb::handle recovering, nb::handle ws, nb::handle law, nb::handle fill, nb::handle row_labels,
                 bool input_bounds) {
    statuses[2] = nb::borrow(recovering);
    law_out = nb::borrow(law);
    filler = nb::borrow(fill);
    labels = nb::borrow(row_labels);
    bounded = input_bounds;
    attr_any_violated = nb::steal(PyUnicode_InternFromString("any_violated"));
    attr_any_binding = nb::steal(PyUnicode_InternFromString("any_binding"));
    attr_bound_ready = nb::steal(PyUnicode_InternFromString("_bound_ready"));
    attr_filler = nb::steal(PyUnicode_InternFromString("_filler"));
    ndarray_type = nb::borrow(ndarray);
    state_type = nb::borrow(state);
    joint = attrs.size() == 2;
    for (std::size_t i = 0; i < attrs.size(); ++i) names[i] = nb::borrow(attrs[i]);
    statuses[0] = nb::borrow(ok);
    statuses[1] = nb::borrow(corrected);
    auto a = nb::cast<nb::ndarray<uint8_t, nb::c_contig, nb::device::cpu>>(ws);
    ws_buf = nb::borrow(ws);
    ws_bytes = a.data();
    n_bytes = a.size();
    attr_status = nb::steal(PyUnicode_InternFromString("status"));  // (interned: SetAttr looks it up as is)
    attr_solve_time = nb::steal(PyUnicode_InternFromString("solve_time"));
    attr_detail = nb::steal(PyUnicode_InternFromString("_detail"));
    attr_violation = nb::steal(PyUnicode_InternFromString("violation"));
    attr_pending = nb::steal(PyUnicode_InternFromString("_pending"));
  }

  // out: the result step() fills on the steps this path completes (None: none); buf: its byte buffer
  void bind_out(nb::handle out, nb::handle buf) {
    if (out.is_none()) {
      out_obj = nb::object(); out_buf = nb::object(); out_bytes = nullptr;
      return;
    }
    auto a = nb::cast<nb::ndarray<uint8_t, nb::c_contig, nb::device::cpu>>(buf);
    if (a.size() != n_bytes) throw nb::value_error("out: a buffer of another size than the workspace's");
    out_obj = nb::borrow(out);
    out_buf = nb::borrow(buf);
    out_bytes = a.data();
  }

  // An exact numpy float64 vector of n numbers in native byte order, aligned, any stride: its data read from the
  // array's own fields (numpy's ndarraytypes.h: inline accessors, no numpy API call), where an ndarray argument or
  // the buffer protocol would cost more than the step. The caller holds a reference to the array.
  struct Vec {
    const double* data = nullptr;
    std::ptrdiff_t stride = 0;  // in doubles
    bool take(PyObject* o, PyObject* ndarray, npy_intp n) {
      if (o == nullptr || Py_TYPE(o) != reinterpret_cast<PyTypeObject*>(ndarray)) return false;
      auto* a = reinterpret_cast<PyArrayObject*>(o);
      if (PyArray_NDIM(a) != 1 || PyArray_DIMS(a)[0] != n || PyArray_TYPE(a) != NPY_DOUBLE ||
          PyArray_ISBYTESWAPPED(a) || !(PyArray_FLAGS(a) & NPY_ARRAY_ALIGNED) || PyArray_STRIDES(a)[0] % 8 != 0)
        return false;
      data = static_cast<const double*>(PyArray_DATA(a));
      stride = PyArray_STRIDES(a)[0] / 8;
      return true;
    }
    const double* ptr() const { return data; }
    void copy(double* dst, npy_intp n) const {
      for (npy_intp i = 0; i < n; ++i) dst[i] = data[i * stride];
    }
  };

  int step_fast(nb::handle state, nb::handle u_nom, nb::handle out) {
    PyObject* st = state.ptr();
    if (Py_TYPE(st) != reinterpret_cast<PyTypeObject*>(state_type.ptr())) return UNTAKEN;
    PyObject* nd = ndarray_type.ptr();
    const npy_intp nu = core->input_dim();
    Vec u;
    if (!u.take(u_nom.ptr(), nd, nu)) return UNTAKEN;
    int code;
    if (joint) {
      if (core->kinematics() == nullptr) return UNTAKEN;
      nb::object q = nb::steal(PyObject_GetAttr(st, names[0].ptr()));
      nb::object v = nb::steal(PyObject_GetAttr(st, names[1].ptr()));
      if (!q.is_valid() || !v.is_valid()) {
        PyErr_Clear();
        return UNTAKEN;
      }
      Vec qv, vv;
      if (!qv.take(q.ptr(), nd, static_cast<npy_intp>(nq)) || !vv.take(v.ptr(), nd, nu)) return UNTAKEN;
      qv.copy(qbuf.data(), static_cast<npy_intp>(nq));
      vv.copy(vbuf.data(), nu);
      nb::gil_scoped_release release;
      released_gil = PyGILState_Check() == 0;
      code = core->step_joint(qbuf.data(), vbuf.data(), u.ptr(), u.stride);
    } else {
      nb::object a[3];
      for (int i = 0; i < 3; ++i) {
        a[i] = nb::steal(PyObject_GetAttr(st, names[i].ptr()));
        if (!a[i].is_valid()) {
          PyErr_Clear();
          return UNTAKEN;
        }
      }
      double pc[3], qc[4], tc[6];
      Vec p, q, t;
      if (!p.take(a[0].ptr(), nd, 3) || !q.take(a[1].ptr(), nd, 4) || !t.take(a[2].ptr(), nd, 6)) return UNTAKEN;
      p.copy(pc, 3);
      q.copy(qc, 4);
      t.copy(tc, 6);
      nb::gil_scoped_release release;
      released_gil = PyGILState_Check() == 0;
      code = core->step(pc, qc, tc, u.ptr(), u.stride);
    }
    return fill_out(code, out);
  }

  // qp_result on the solver's x when it is a plain float64 vector (else UNTAKEN: Python calls qp_result), an
  // ok/corrected step's result filled into the bound out as step_fast does
  int qp_result_fast(nb::handle x, nb::handle out) {
    Vec v;
    if (!v.take(x.ptr(), ndarray_type.ptr(), core->input_dim())) return UNTAKEN;
    return fill_out(core->qp_result(v.ptr(), v.stride), out);
  }

  // an ok/corrected step into the bound out (DONE), and a recovering one whose detail Python would leave pending
  // (SafetyFilter._compiled_detail: no note, no row out of the input bounds' reach); else the code as it is
  int fill_out(int code, nb::handle out) {
    if (out_bytes == nullptr || out.ptr() != out_obj.ptr()) return code;
    nb::object pending = nb::none();
    if (code == RECOVERING) {
      if (core->note() != NOTE_NONE || core->prediction_failed() || (bounded && !core->reach_clear())) return code;
      const int m = core->size();
      double worst = ws_h[0];  // max(h.tolist()): the first of the largest
      for (int i = 1; i < m; ++i)
        if (ws_h[i] > worst) worst = ws_h[i];
      const std::string& more = core->backend_detail();
      nb::object violated = nb::steal(PyBytes_FromStringAndSize(reinterpret_cast<const char*>(ws_violated), m));
      if (!violated.is_valid()) throw nb::python_error();
      pending = nb::make_tuple(labels, violated, worst, more.empty() ? nb::none() : nb::object(nb::str(more.c_str())));
      PyObject* law = law_out.ptr();
      if (PyObject_SetAttr(law, attr_any_violated.ptr(), core->any_violated() ? Py_True : Py_False) != 0 ||
          PyObject_SetAttr(law, attr_any_binding.ptr(), core->any_binding() ? Py_True : Py_False) != 0 ||
          PyObject_SetAttr(law, attr_bound_ready.ptr(), Py_False) != 0 ||
          PyObject_SetAttr(law, attr_filler.ptr(), filler.ptr()) != 0)
        throw nb::python_error();
    } else if (code != 0 && code != 1) {
      return code;
    }
    std::memcpy(out_bytes, ws_bytes, n_bytes);
    PyObject* o = out.ptr();
    nb::object solve_time = nb::float_(core->solve_time()), violation = nb::float_(core->violation());
    if (PyObject_SetAttr(o, attr_status.ptr(), statuses[code == RECOVERING ? 2 : code].ptr()) != 0 ||
        PyObject_SetAttr(o, attr_solve_time.ptr(), solve_time.ptr()) != 0 ||
        PyObject_SetAttr(o, attr_detail.ptr(), Py_None) != 0 ||
        PyObject_SetAttr(o, attr_violation.ptr(), violation.ptr()) != 0 ||
        PyObject_SetAttr(o, attr_pending.ptr(), pending.ptr()) != 0)
      throw nb::python_error();
    return DONE;
  }
};

// The core holds Python objects that hold it (the LawResult's filler is its bound fill_bound): the garbage
// collector sees them through these, so a dropped filter is freed
int filter_traverse(PyObject* self, visitproc visit, void* arg) {
  Py_VISIT(Py_TYPE(self));
  if (!nb::inst_ready(self)) return 0;
  PyFilter* f = nb::inst_ptr<PyFilter>(self);
  for (const nb::object* o : {&f->law_out, &f->filler, &f->out_obj, &f->out_buf, &f->labels, &f->state_type})
    Py_VISIT(o->ptr());
  return 0;
}

int filter_clear(PyObject* self) {
  PyFilter* f = nb::inst_ptr<PyFilter>(self);
  f->out_bytes = nullptr;  // (fill_out then fills nothing)
  for (nb::object* o : {&f->law_out, &f->filler, &f->out_obj, &f->out_buf, &f->labels, &f->state_type}) o->reset();
  return 0;
}

PyType_Slot filter_slots[] = {{Py_tp_traverse, reinterpret_cast<void*>(filter_traverse)},
                              {Py_tp_clear, reinterpret_cast<void*>(filter_clear)},
                              {0, nullptr}};

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "The compiled core of safetyfilter (C++17, Eigen, Pinocchio): the fused filter step.";
  // the Pinocchio the core was built against: a process running another one must not hand it a model
  m.attr("pinocchio_version") = pinocchio_version();
  nb::class_<PyFilter>(m, "Filter", nb::type_slots(filter_slots))
      .def(nb::init<nb::list, nb::dict, In, nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu>, In, double,
                    double, double, nb::dict, bool, In, In, nb::object>(),
           nb::arg("blocks"), nb::arg("law"), nb::arg("gamma"), nb::arg("rd"), nb::arg("tol"), nb::arg("rcond"),
           nb::arg("dt"), nb::arg("check_tol"), nb::arg("ws"), nb::arg("external"), nb::arg("u_lo"), nb::arg("u_hi"),
           nb::arg("robot") = nb::none())
      .def("step", &PyFilter::step)
      .def("step_joint", &PyFilter::step_joint)
      .def("bind_fast", &PyFilter::bind_fast)
      .def("qp_result_fast", &PyFilter::qp_result_fast, nb::arg("x").none(), nb::arg("out").none())
      .def("bind_out", &PyFilter::bind_out, nb::arg("out").none(), nb::arg("buf").none())
      .def("step_fast", &PyFilter::step_fast, nb::arg("state").none(), nb::arg("u_nom").none(), nb::arg("out").none())
      .def_prop_ro("computes_kinematics", [](const PyFilter& f) { return f.core->kinematics() != nullptr; })
      .def("frame_kinematics",  // the last step's frame kinematics (copies, for tests): p, R, twist, J, drift
           [](PyFilter& f) {
             const Kinematics* k = f.core->kinematics();
             if (k == nullptr) throw nb::value_error("the core does not compute this filter's kinematics");
             const std::size_t nv = static_cast<std::size_t>(k->nv());
             auto arr = [](const double* d, std::initializer_list<std::size_t> shape) {
               std::size_t n = 1;
               for (std::size_t x : shape) n *= x;
               double* buf = new double[n];
               std::copy(d, d + n, buf);
               nb::capsule owner(buf, [](void* p) noexcept { delete[] static_cast<double*>(p); });
               return nb::ndarray<nb::numpy, double>(buf, shape, owner);
             };
             return nb::make_tuple(arr(k->position(), {3}), arr(k->rotation(), {3, 3}), arr(k->twist(), {6}),
                                   arr(k->jacobian(), {6, nv}), arr(k->drift(), {6}));
           })
      .def("body_points",  // the last step's points of body i (copies, for tests): p, pdot, drift, J_p
           [](PyFilter& f, int i) {
             const Kinematics* k = f.core->kinematics();
             if (k == nullptr || i < 0 || i >= static_cast<int>(k->bodies().size()))
               throw nb::value_error("no such body in the core");
             const BodyPoints& b = k->bodies()[i];
             const std::size_t n = b.size(), nv = static_cast<std::size_t>(k->nv());
             auto arr = [](const std::vector<double>& d, std::initializer_list<std::size_t> shape) {
               double* buf = new double[d.size()];
               std::copy(d.begin(), d.end(), buf);
               nb::capsule owner(buf, [](void* p) noexcept { delete[] static_cast<double*>(p); });
               return nb::ndarray<nb::numpy, double>(buf, shape, owner);
             };
             return nb::make_tuple(arr(b.p, {n, 3}), arr(b.pdot, {n, 3}), arr(b.drift, {n, 3}), arr(b.Jp, {n, 3, nv}));
           })
      .def("step_frame", &PyFilter::step_frame)
      .def("set_qp", &PyFilter::set_qp)
      .def("qp_result", &PyFilter::qp_result)
      .def_prop_ro("qp_rounds", [](const PyFilter& f) { return f.core->qp_rounds(); })
      .def_prop_ro("note", [](const PyFilter& f) { return f.core->note(); })
      .def_prop_ro("violation", [](const PyFilter& f) { return f.core->violation(); })
      .def_prop_ro("measured", [](const PyFilter& f) { return f.core->measured(); })
      .def_prop_ro("solve_time", [](const PyFilter& f) { return f.core->solve_time(); })
      .def_prop_ro("any_violated", [](const PyFilter& f) { return f.core->any_violated(); })
      .def_prop_ro("any_binding", [](const PyFilter& f) { return f.core->any_binding(); })
      .def_prop_ro("backend_detail", [](const PyFilter& f) { return f.core->backend_detail(); })
      .def_prop_ro("status_claimed", [](const PyFilter& f) { return f.core->status_before_fallback(); })
      .def_ro("released_gil", &PyFilter::released_gil)
      .def("set_prediction_window",
           [](PyFilter& f, nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> rows, In a, double T,
              double factor) {
             PredictionWindow w;
             w.rows.assign(rows.data(), rows.data() + rows.size());
             w.a = to_vector(a);
             w.T = T;
             w.factor = factor;
             f.core->set_window(std::move(w));
           })
      .def("set_prediction",
           [](PyFilter& f, double T, nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> rows,
              nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> blocks,
              nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> starts, F64 A_e, F64 b_e, F64 hdot_e) {
             auto ints = [](const nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu>& a) {
               return std::vector<int>(a.data(), a.data() + a.size());
             };
             f.keep.push_back(nb::cast(A_e));
             f.keep.push_back(nb::cast(b_e));
             f.keep.push_back(nb::cast(hdot_e));
             f.core->set_prediction(T, ints(rows), ints(blocks), ints(starts), A_e.data(), b_e.data(), hdot_e.data());
           })
      .def("set_manipulator_prediction",
           [](PyFilter& f, double T, nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> rows,
              nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> blocks,
              nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> starts,
              nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> sizes,
              nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu> task, F64 A_e, F64 b_e, F64 hdot_e) {
             auto ints = [](const nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu>& a) {
               return std::vector<int>(a.data(), a.data() + a.size());
             };
             if (f.core->kinematics() == nullptr) throw nb::value_error("the core does not compute this filter's kinematics");
             f.keep.push_back(nb::cast(A_e));
             f.keep.push_back(nb::cast(b_e));
             f.keep.push_back(nb::cast(hdot_e));
             std::vector<unsigned char> flags(task.data(), task.data() + task.size());
             f.core->set_manipulator_prediction(T, ints(rows), ints(blocks), ints(starts), ints(sizes),
                                                std::move(flags), A_e.data(), b_e.data(), hdot_e.data());
           })
      .def_prop_ro("predicts", [](const PyFilter& f) { return f.core->predicts(); })
      .def_prop_ro("predicting", [](const PyFilter& f) { return f.core->predicting(); })
      .def_prop_ro("predicted_steps", [](const PyFilter& f) { return f.core->predicted_steps(); })
      .def_prop_ro("numpy_steps", [](const PyFilter& f) { return f.core->numpy_steps(); })
      .def("abandon", [](PyFilter& f) { return f.core->abandon(); })
      .def_prop_ro("prediction_failed", [](const PyFilter& f) { return f.core->prediction_failed(); })
      .def_prop_ro("prediction_miss", [](const PyFilter& f) { return f.core->prediction_miss(); })
      .def("prediction_missed", [](const PyFilter& f) { return f.core->prediction_missed(); })
      .def("fill_bound", [](PyFilter& f) { f.core->fill_bound(); })
      .def("reach_clear", [](const PyFilter& f) { return f.core->reach_clear(); });
}
